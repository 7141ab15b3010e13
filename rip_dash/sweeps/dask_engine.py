"""The Dask back end of :mod:`rip_dash.sweeps.engine`; imported only when a sweep runs on Dask.

``distributed`` is imported here and nowhere else, so neither ``import rip_dash`` nor the
dashboard pays for it (``tests/test_sweep.py`` checks ``sys.modules``). See
:mod:`rip_dash.sweeps.engine` for pointing rip_dash at a cluster of several machines.
"""

from __future__ import annotations

import contextlib
import logging
import socket
from collections.abc import Iterator
from typing import Any

from rip_dash.sweeps.engine import Chunk, Progress, Recipe, SweepError, _cancelled, run_chunk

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
    bounds: list[tuple[int, int]],
    workers: int,
    address: Any,
    cancel: Any,
    total: int,
) -> Iterator[Progress]:
    """:func:`rip_dash.sweeps.engine.iter_sweep` on a Dask cluster: one task per chunk."""
    import distributed

    client, cluster = connect(address, workers)
    owned = client is not address  # a client this call made is closed at the end
    futures: list[Any] = []
    try:
        shared = client.scatter(recipe, broadcast=True, hash=False)  # once, not once per task
        futures = [client.submit(run_chunk, shared, s, e, pure=False) for s, e in bounds]
        done = 0
        for fut in distributed.as_completed(futures):
            if _cancelled(cancel):
                return
            chunk: Chunk = fut.result()
            done += chunk.stop - chunk.start
            yield Progress(done, total, chunk)
    finally:
        if futures:
            with contextlib.suppress(Exception):
                client.cancel(futures)
        if owned:
            client.close()
        if cluster is not None:
            cluster.close()
