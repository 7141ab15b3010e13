"""The Dask back end of :mod:`rip_dash.sweeps.engine`.

``distributed`` is imported here and nowhere else, and only inside the functions that
connect or run a sweep, so neither ``import rip_dash`` nor the dashboard pays for it
(``tests/test_sweep.py`` checks ``sys.modules``). The engine imports this module and
hands it the function that runs a chunk; this module knows only
:mod:`rip_dash.sweeps.base`. See
:mod:`rip_dash.sweeps.engine` for pointing rip_dash at a cluster of several machines.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import socket
from collections.abc import Iterator
from typing import Any

from rip_dash.sweeps.base import Cancel, Chunk, ChunkRunner, Progress, Recipe, SweepError, is_cancelled

__all__ = ["CONNECT_TIMEOUT", "connect", "iter_dask"]

#: Seconds to open a TCP connection to a scheduler, then to complete Dask's handshake; an
#: unreachable address fails within their sum (the command line then exits 2).
PROBE_TIMEOUT = 3.0
CONNECT_TIMEOUT = 5.0


def connect(address: Any, workers: int) -> tuple[Any, Any]:
    """A connected ``distributed.Client`` and the cluster this call started (or None).

    Parameters
    ----------
    address : str or distributed.Client
        ``'local'``: start a ``LocalCluster`` of ``workers`` single-threaded processes
        on 127.0.0.1; ``'tcp://HOST:PORT'`` (or any address ``distributed`` accepts): an
        existing scheduler; a ``Client``: used as is.
    workers : int
        Processes of a local cluster.

    Raises
    ------
    SweepError
        If the scheduler cannot be reached within :data:`CONNECT_TIMEOUT` seconds, or
        the address is malformed.
    """
    try:
        import distributed
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise SweepError(f"--dask needs dask[distributed]: {exc}") from None
    if isinstance(address, distributed.Client):
        return address, None
    if not isinstance(address, str) or not address.strip():
        raise SweepError(f"a Dask scheduler address must be 'local' or tcp://HOST:PORT, got {address!r}")
    if address == "local":
        cluster = distributed.LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",  # None would still serve on :8787
            silence_logs=logging.ERROR,
        )
        return distributed.Client(cluster), cluster
    if "://" not in address:
        raise SweepError(f"a Dask scheduler address must be 'local' or tcp://HOST:PORT, got {address!r}")
    _probe(address)
    try:
        with _quiet():
            client = distributed.Client(address, timeout=CONNECT_TIMEOUT)
    except Exception as exc:  # OSError, TimeoutError, ValueError: every way a connect fails
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise SweepError(f"cannot reach the Dask scheduler at {address}: {reason}") from None
    return client, None


def _probe(address: str) -> None:
    """Fail fast on a refused or unroutable ``tcp://HOST:PORT``: Dask retries until its timeout."""
    scheme, _, rest = address.partition("://")
    if scheme != "tcp":
        return  # tls://, inproc:// ...: left to distributed
    host, sep, port = rest.rstrip("/").rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise SweepError(f"a Dask scheduler address must be tcp://HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=PROBE_TIMEOUT).close()
    except (OSError, UnicodeError) as exc:  # refused, timed out, unknown host
        reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise SweepError(f"cannot reach the Dask scheduler at {address}: {reason}") from None


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence distributed's connection-retry log lines (the error says it in one line)."""
    log = logging.getLogger("distributed")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        log.setLevel(level)


def iter_dask(
    recipe: Recipe,
    bounds: Iterator[tuple[int, int]],
    total: int,
    workers: int,
    address: Any,
    cancel: Cancel,
    run: ChunkRunner,
    window: int,
) -> Iterator[Progress]:
    """:func:`rip_dash.sweeps.engine.iter_sweep` on a Dask cluster: one task ``run(recipe, start, stop)``
    per chunk, at most ``window`` of them submitted and not yet consumed (the next one is
    submitted as one finishes), so the client holds a bounded number of futures and results."""
    import distributed

    client, cluster = connect(address, workers)
    owned = client is not address  # a client this call made is closed at the end
    futures: set[Any] = set()
    try:
        shared = client.scatter(recipe, broadcast=True, hash=False)  # once, not once per task
        futures = {client.submit(run, shared, s, e, pure=False) for s, e in itertools.islice(bounds, window)}
        queue = distributed.as_completed(futures)
        done = 0
        for fut in queue:
            futures.discard(fut)
            if is_cancelled(cancel):
                return
            chunk: Chunk = fut.result()
            fut.release()
            done += chunk.stop - chunk.start
            yield Progress(done, total, chunk)
            following = next(bounds, None)
            if following is not None:
                new = client.submit(run, shared, *following, pure=False)
                futures.add(new)
                queue.add(new)
    finally:
        if futures:
            with contextlib.suppress(Exception):
                client.cancel(list(futures))
        if owned:
            client.close()
        if cluster is not None:
            cluster.close()
