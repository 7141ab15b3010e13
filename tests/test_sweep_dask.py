"""Sweeps on a real ``distributed`` cluster: a scheduler and worker processes on 127.0.0.1.

The outcomes must equal the local ones bitwise; an unreachable scheduler is one line and
exit status 2.
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time

import distributed
import pytest

from rip_dash.cli import main
from rip_dash.sim.simulate import SimSpec
from rip_dash.sweeps.engine import run_sweep
from rip_dash.sweeps.roa import RegionRecipe
from rip_dash.sweeps.robustness import MonteCarlo

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cluster():
    # real processes, not threads: each worker imports rip_dash and loads the compiled kernel
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0"
    ) as c:
        yield c


@pytest.fixture(scope="module")
def monte_carlo(designs) -> MonteCarlo:
    spec = SimSpec(duration=2.0, x0=(0.0, math.radians(6.0), 0.0, 0.0), noise_std=0.001)
    return MonteCarlo(designs, spec, ("fsf", "lqr", "pid"), 30, 25.0, seed=9)


def test_cluster_outcomes_equal_local(cluster, monte_carlo, designs):
    local = run_sweep(monte_carlo)
    with distributed.Client(cluster) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        remote = run_sweep(monte_carlo, dask=client, chunk_size=13)
        assert remote.equal(local)
        # the tasks really ran in the worker processes
        assert (
            sum(
                client.run(
                    lambda: __import__("sys").modules.get("rip_dash.sweeps.engine") is not None
                ).values()
            )
            == 2
        )
        roa = RegionRecipe(designs, SimSpec(controller="lqr"), (-30.0, 0.0, 30.0), (-300.0, 0.0, 300.0))
        assert run_sweep(roa, dask=client, chunk_size=2).equal(run_sweep(roa))


def test_cancel_on_the_cluster(cluster, monte_carlo):
    from rip_dash.sweeps.engine import iter_sweep

    stop = threading.Event()
    with distributed.Client(cluster) as client:
        seen = []
        for p in iter_sweep(monte_carlo, dask=client, chunk_size=5, cancel=stop):
            seen.append(p.done)
            stop.set()
        assert len(seen) == 1 and seen[0] < len(monte_carlo)
        # the cluster is still usable afterwards: nothing of the cancelled sweep is left running
        assert run_sweep(monte_carlo, dask=client, chunk_size=45).equal(run_sweep(monte_carlo))


def test_cli_on_a_scheduler_address(cluster, capsys):
    argv = [
        "roa",
        "--controller",
        "fsf",
        "--alpha-deg",
        "-30:30:5",
        "--alpha-dot-deg",
        "-300:300:5",
        "--json",
    ]
    assert main(argv) == 0
    local = json.loads(capsys.readouterr().out)
    assert main([*argv, "--dask", cluster.scheduler_address]) == 0
    assert json.loads(capsys.readouterr().out) == local
    assert any(local["success"][2]) and not all(all(row) for row in local["success"])


def test_dask_local_starts_its_own_cluster(monte_carlo):
    small = MonteCarlo(monte_carlo.designs, monte_carlo.spec, ("lqr",), 6, 25.0, seed=9)
    assert run_sweep(small, dask="local", workers=2).equal(run_sweep(small))


def test_unreachable_scheduler_one_line_within_10_s(capsys):
    with socket.socket() as probe:  # a port nothing listens on once this socket is closed
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    start = time.monotonic()
    assert main(["roa", "--controller", "lqr", "--dask", f"tcp://127.0.0.1:{port}"]) == 2
    assert time.monotonic() - start < 10.0  # the timeout
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot reach the Dask scheduler" in err


def test_a_sweep_of_any_length_starts_at_once_with_a_window_of_chunks(cluster, monte_carlo):
    from rip_dash.sweeps.engine import IN_FLIGHT, iter_sweep

    endless = MonteCarlo(monte_carlo.designs, monte_carlo.spec, ("lqr",), 10**11, 25.0, seed=9)
    with distributed.Client(cluster) as client:
        sweep = iter_sweep(endless, dask=client, workers=2, chunk_size=3)
        held = []
        for _ in range(6):
            p = next(sweep)
            held.append(len(client.futures))  # the chunks submitted and not consumed, and the recipe
        sweep.close()
        assert p.total == 10**11 and p.done == 18
        assert max(held) <= IN_FLIGHT * 2 + 1
        assert run_sweep(monte_carlo, dask=client, chunk_size=7).equal(run_sweep(monte_carlo))


def test_a_streamed_monte_carlo_on_the_cluster_equals_the_local_one(cluster, monte_carlo):
    from rip_dash.sweeps.engine import stream_sweep
    from rip_dash.sweeps.robustness import RobustnessStream

    local = RobustnessStream(monte_carlo)
    stream_sweep(monte_carlo, local.add, chunk_size=4)
    remote = RobustnessStream(monte_carlo)
    with distributed.Client(cluster) as client:
        stream_sweep(monte_carlo, remote.add, dask=client, chunk_size=4)
    assert remote.chunks == local.chunks == math.ceil(len(monte_carlo) / 4) and remote.most_rows == 4
    a, b = local.summary(), remote.summary()
    for name in monte_carlo.controllers:  # counts and histograms do not depend on the order of the chunks
        for key in ("n", "successes", "settling_time", "peak_voltage"):
            assert a[name][key] == b[name][key], key
        assert [w["sample"] for w in a[name]["worst"]] == [w["sample"] for w in b[name]["worst"]]
        for x, y in zip(a[name]["influence"], b[name]["influence"], strict=True):
            assert x["parameter"] == y["parameter"]
            assert x["correlation"] == pytest.approx(y["correlation"], abs=1e-12)


def test_cli_streams_a_monte_carlo_beyond_the_local_limit(cluster, capsys, monkeypatch):
    from rip_dash.sweeps import robustness as robustness_module

    monkeypatch.setattr(robustness_module, "LOCAL_MAX_RUNS", 10)  # so 2 x 8 runs stream
    argv = ["robustness", "--controllers", "fsf,lqr", "--samples", "8", "--duration", "1", "--json"]
    assert main([*argv, "--dask", cluster.scheduler_address, "--chunk-size", "3"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["lqr"]["approximate"] is True and data["lqr"]["n"] == 8
    monkeypatch.undo()
    assert main(argv) == 0  # within the real limit: every row kept, exact
    exact = json.loads(capsys.readouterr().out)
    assert "approximate" not in exact["lqr"]
    assert [w["sample"] for w in exact["fsf"]["worst"]] == [w["sample"] for w in data["fsf"]["worst"]]
    assert exact["fsf"]["successes"] == data["fsf"]["successes"]
