"""Serving the dashboard from several processes, and telling a tab its server restarted.

* :mod:`~rip_dash.ui.web.front`: the asyncio front on the public port that routes each
  tab's websocket to one worker process and splices the bytes (no viser);
* :mod:`~rip_dash.ui.web.pool`: starts the worker processes, watches them, stops them all
  (no viser);
* :mod:`~rip_dash.ui.web.worker`: one worker process (``python -m rip_dash.ui.web.worker``);
* :mod:`~rip_dash.ui.web.restart`: the "server restarted" notice, through the browser's
  localStorage.
"""
