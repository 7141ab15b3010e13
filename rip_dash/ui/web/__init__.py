"""The page's plumbing shared by every tab, and serving it from several processes.

* :mod:`~rip_dash.ui.web.layout`: panel widths for small windows; :mod:`~rip_dash.ui.web.tabs`:
  tabs in two levels; :mod:`~rip_dash.ui.web.upload`: upload buttons renewed after an upload;
* :mod:`~rip_dash.ui.web.netlog`: one-line logs for port probes and malformed frames;
* :mod:`~rip_dash.ui.web.worker`: the latest-wins recompute thread (no viser);
* :mod:`~rip_dash.ui.web.casts`: viser's prop casts with their types built once;
* :mod:`~rip_dash.ui.web.front`: the asyncio front on the public port that routes each
  tab's websocket to one worker process and splices the bytes (no viser);
* :mod:`~rip_dash.ui.web.pool`: starts the worker processes, watches them, stops them all
  (no viser);
* :mod:`~rip_dash.ui.web.worker_process`: one worker process
  (``python -m rip_dash.ui.web.worker_process``);
* :mod:`~rip_dash.ui.web.restart`: the "server restarted" notice, through the browser's
  localStorage.
"""
