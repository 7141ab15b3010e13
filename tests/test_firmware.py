"""The exported firmware (rip_dash.firmware): the C controller against its Python reference
through ctypes, in the loop on rip_dash's own plant, on the cross toolchains (Cortex-M4F,
ATmega328P in simavr, an Arduino Uno sketch), and its self-test against wiring mistakes."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rip_dash.design import Designs, design_all
from rip_dash.firmware.adapter import firmware_spec
from rip_dash.firmware.arduino import sketch_ino
from rip_dash.firmware.build import (
    HostController,
    avr_selftest_run,
    build_host,
    code_size,
    compile_arduino_sketch,
    cross_compile,
)
from rip_dash.firmware.emit_c import SELFTEST_TOL_F32, c_files, selftest_counts, selftest_expected
from rip_dash.firmware.reference import MODE_BALANCE, MODE_FAULT, MODE_SWING, Reference, run_reference
from rip_dash.firmware.sil import run_sil
from rip_dash.firmware.spec import FirmwareError, FirmwareSpec
from rip_dash.params import load_preset
from rip_dash.simulate import SimSpec, simulate

HANGING = (0.0, math.pi, 0.0, 0.0)
FIVE_DEG = (0.0, math.radians(5.0), 0.0, 0.0)


def _write(spec: FirmwareSpec, out: Path, f32: bool) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    for name, text in c_files(spec, f32=f32).items():
        (out / name).write_text(text, encoding="utf-8")
    return out


def _host(spec: FirmwareSpec, tmp: Path, f32: bool, tag: str = "") -> HostController:
    src = _write(spec, tmp / f"src{tag}{int(f32)}", f32)
    return HostController(build_host(src, tmp / f"librip{tag}{int(f32)}.so"), f32)


@pytest.fixture(scope="module")
def swing_spec(designs: Designs) -> FirmwareSpec:
    sim = SimSpec(controller="lqr", quantize=True, swingup=True, x0=HANGING, duration=10.0)
    return firmware_spec(designs, sim, "lqr", theta_limit_deg=3600.0)


def _random_counts(rng: np.random.Generator, n: int, cpr: int) -> np.ndarray:
    """Random walks of both encoders: balance, swings through +-pi and catches in one sequence."""
    th = np.cumsum(rng.integers(-3, 4, n))
    al = np.cumsum(rng.integers(-6, 7, n)) + rng.integers(-2, 3, n)
    al[n // 3 :] += np.cumsum(rng.integers(-40, 41, n - n // 3))  # fast turns: wraps, swing, catches
    return np.column_stack([th, al % (8 * cpr) - 4 * cpr])


def test_spec_rejects_bad_shapes(swing_spec: FirmwareSpec) -> None:
    fields = {f: getattr(swing_spec, f) for f in swing_spec.__dataclass_fields__}
    with pytest.raises(FirmwareError, match="Bc must have shape"):
        FirmwareSpec(**{**fields, "Bc": np.zeros((3, 2))})
    with pytest.raises(FirmwareError, match="counts_alpha"):
        FirmwareSpec(**{**fields, "counts_alpha": 1})
    with pytest.raises(FirmwareError, match="catch_enter"):
        FirmwareSpec(**{**fields, "catch_enter": 1.0, "catch_exit": 0.5})
    with pytest.raises(FirmwareError, match="finite"):
        FirmwareSpec(**{**fields, "Ac": np.full((swing_spec.nc, swing_spec.nc), np.nan)})


@pytest.mark.parametrize("f32", [False, True], ids=["float64", "float32"])
def test_host_build_matches_reference_on_random_sequences(
    swing_spec: FirmwareSpec, tmp_path: Path, f32: bool
) -> None:
    """Every sample through ctypes; float64 to 1e-12 relative, float32 within its tolerance."""
    host = _host(swing_spec, tmp_path, f32)
    counts = _random_counts(np.random.default_rng(7), 20000, swing_spec.counts_alpha)
    u_ref, m_ref = run_reference(swing_spec, counts)
    u, m = host.run(counts)
    assert {MODE_SWING, MODE_BALANCE} <= set(m_ref.tolist())  # the sequence exercises both
    if not f32:
        np.testing.assert_array_equal(m, m_ref)
        assert np.all(np.abs(u - u_ref) <= 1e-12 * np.maximum(1.0, np.abs(u_ref)))
    else:  # float32: agree while both follow the same modes; the sign law may flip at rounding
        same = m == m_ref
        assert same.mean() > 0.95
        assert np.median(np.abs(u - u_ref)[same]) < 1e-5  # measured 1.5e-6 V
        assert np.abs(u - u_ref)[same].max() < 1e-3  # measured 3.4e-4 V


@pytest.mark.parametrize("f32", [False, True], ids=["float64", "float32"])
def test_selftest_passes_and_matches_the_embedded_outputs(
    swing_spec: FirmwareSpec, tmp_path: Path, f32: bool
) -> None:
    host = _host(swing_spec, tmp_path, f32)
    assert host.selftest() == 0
    u_ref, m_ref = selftest_expected(swing_spec)
    u, m = host.run(selftest_counts(swing_spec))
    np.testing.assert_array_equal(m, m_ref)
    assert np.abs(u - u_ref).max() < (SELFTEST_TOL_F32 if f32 else 1e-12)
    assert m_ref[-2] == m_ref[-1] == MODE_FAULT and u[-1] == 0.0  # the limit latches
    assert np.float32(host.step_float(0, 0)) == np.float32(0.0)  # still FAULT: rip_step's float too


def test_fault_latches_until_init(swing_spec: FirmwareSpec, tmp_path: Path) -> None:
    host = _host(swing_spec, tmp_path, False)
    limit_counts = int(swing_spec.theta_limit / swing_spec.theta_step) + 2
    assert host.step(0, 10) != 0.0 and host.mode == MODE_BALANCE
    assert host.step(limit_counts, 10) == 0.0 and host.mode == MODE_FAULT
    assert host.step(0, 10) == 0.0 and host.mode == MODE_FAULT
    host.init()
    assert host.step(0, 10) != 0.0 and host.mode == MODE_BALANCE


def test_export_cli_writes_c_and_refuses_bad_input(tmp_path: Path) -> None:
    env_cmd = [sys.executable, "-m", "rip_dash", "export"]
    ok = subprocess.run([*env_cmd, "--format", "c", "--controller", "lqr", "--quantize", "-o",
                         str(tmp_path / "c")], capture_output=True, text=True)  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    header = (tmp_path / "c" / "rip_controller.h").read_text()
    for needle in (
        "RIP_TS",
        "RIP_MODE_FAULT",
        "float rip_step(rip_controller_t *c",
        "[counts/rev]",
        "(90 deg)",
    ):
        assert needle in header
    for args, msg in [
        (["--format", "c", "--controller", "nope", "-o", str(tmp_path / "x")], "controller"),
        (["--format", "c", "-o", "/proc/no/such/dir"], "cannot write"),
        (["--format", "c", "--controller", "lqr", "--x0", "0,1.2,0,0", "-o", str(tmp_path / "y")], "--force"),
        (["--format", "arduino", "-o", str(tmp_path / "bad-name")], "sketch folder"),
        (
            ["--format", "c", "--swingup", "--x0", "0,3.14159,0,0", "--quantize", "-o", str(tmp_path / "z")],
            "beyond --theta-limit-deg 90",
        ),  # the paper's swing-up turns the arm to 114 deg
    ]:
        bad = subprocess.run([*env_cmd, *args], capture_output=True, text=True)
        assert bad.returncode == 2 and msg in bad.stderr and len(bad.stderr.strip().splitlines()) == 1, (
            bad.stderr
        )
    forced_args = ["--format", "c", "--x0", "0,1.2,0,0", "--force", "-o", str(tmp_path / "y")]
    forced = subprocess.run([*env_cmd, *forced_args], capture_output=True, text=True)
    assert forced.returncode == 0 and (tmp_path / "y" / "rip_controller.c").exists()


# ---- software in the loop ----


def _sil_pair(designs: Designs, sim: SimSpec, tmp: Path, f32: bool = False):
    spec = firmware_spec(designs, sim, sim.controller, theta_limit_deg=3600.0)
    host = _host(spec, tmp, f32, tag=sim.controller)
    return spec, run_sil(host.step, lambda: host.mode, designs, sim, spec.ts), simulate(designs, sim)


def test_sil_plant_is_the_kernels_plant(designs: Designs) -> None:
    """The kernel's voltages replayed open loop on the SIL plant give the kernel's trajectory, bit for bit."""
    sim = SimSpec(controller="lqr", quantize=True, x0=FIVE_DEG, duration=10.0, noise_std=1e-3)
    run = simulate(designs, sim)
    it = iter(run.u)
    sil = run_sil(lambda _t, _a: float(next(it)), lambda: 2, designs, sim, sim.dt)
    np.testing.assert_array_equal(sil.x, run.x)


@pytest.mark.parametrize("controller", ["lqr", "fsf"])
def test_sil_swingup_and_catch_matches_simulate(designs: Designs, tmp_path: Path, controller: str) -> None:
    """The C controller (float64) in the loop against ``rip-dash simulate`` of the same law.

    The plant is the kernel's, bit for bit (the replay test), but the voltages agree only to a few
    units in the last place (the compensator's sum order is not the kernel's fastmath one, with
    its FMAs). Between count changes the controller sees no difference, so the unstable upright
    pendulum grows it at its open-loop rate: measured 6e-15 rad at 2 s, 7e-11 rad at 5 s, a few
    counts (3e-3 rad) at 10 s (benchmarks/bench_firmware.py). The modes, the catch sample and
    the balanced ending are the same; the C and the Python reference agree bit for bit.
    """
    sim = SimSpec(controller=controller, quantize=True, swingup=True, x0=HANGING, duration=10.0)
    spec, sil, run = _sil_pair(designs, sim, tmp_path)
    assert run.balanced and run.catch_times
    np.testing.assert_array_equal(sil.mode, run.mode)  # same catch sample, same modes throughout
    err = np.abs(sil.x[:, :2] - run.x[:, :2]).max(axis=1)
    assert err[: int(2.0 / sim.dt)].max() < 1e-12
    assert err.max() < 0.05
    ref = Reference(spec)
    sil_ref = run_sil(ref.step, lambda: ref.mode, designs, sim, spec.ts)
    np.testing.assert_array_equal(sil_ref.x, sil.x)


def test_sil_balance_float32_and_delay_and_pid(
    designs: Designs, designs_pid: Designs, tmp_path: Path
) -> None:
    sim = SimSpec(controller="lqr", quantize=True, x0=FIVE_DEG, duration=10.0)
    _, sil64, run = _sil_pair(designs, sim, tmp_path / "a")
    _, sil32, _ = _sil_pair(designs, sim, tmp_path / "b", f32=True)
    assert np.all(sil32.mode == MODE_BALANCE) and np.all(sil64.mode == MODE_BALANCE)
    assert np.abs(sil32.x[-2000:, 1]).max() < math.radians(1.0)  # float32 balances as well
    assert np.abs(sil64.x[:1000, :2] - run.x[:1000, :2]).max() < 1e-11  # measured 7e-14
    # the PID cascade at its own period (10 ms on 1 ms samples)
    simp = SimSpec(controller="pid", quantize=True, x0=FIVE_DEG, duration=10.0)
    _, silp, runp = _sil_pair(designs_pid, simp, tmp_path / "p")
    assert runp.balanced and np.all(silp.mode == MODE_BALANCE)
    assert np.abs(silp.x[:1000, :2] - runp.x[:1000, :2]).max() < 1e-10  # measured 4e-13
    # the delay-augmented discrete LQR (its past voltages are compensator states fed by Ec)
    qube = load_preset("qube-servo-2")
    dq = design_all(qube, designs.spec.replace(delay_samples=1))
    simd = SimSpec(controller="lqr", quantize=True, x0=FIVE_DEG, duration=5.0, counts=2048,
                   discrete=True, delay=0.001)  # fmt: skip
    _, sild, rund = _sil_pair(dq, simd, tmp_path / "d")
    assert rund.balanced and np.all(sild.mode == MODE_BALANCE)
    assert np.abs(sild.x[:500, :2] - rund.x[:500, :2]).max() < 1e-10


# ---- cross toolchains ----


@pytest.mark.parametrize("f32", [False, True], ids=["float64", "float32"])
@pytest.mark.parametrize("target", ["cm4f", "avr"])
def test_cross_compiles_with_werror(swing_spec: FirmwareSpec, tmp_path: Path, target: str, f32: bool) -> None:
    src = _write(swing_spec, tmp_path / "src", f32)
    size = code_size(cross_compile(src, tmp_path / "rip.o", target), target)
    print(f"{target} {'float32' if f32 else 'float64'}: {size}")
    assert 500 < size["text"] < 32000 and size["bss"] == 0


def test_simavr_atmega328p_matches_host_float32(swing_spec: FirmwareSpec, tmp_path: Path) -> None:
    src = _write(swing_spec, tmp_path / "src", True)
    avr = avr_selftest_run(src, tmp_path / "avr")
    host = HostController(build_host(src, tmp_path / "lib.so"), True)
    u, m = host.run(selftest_counts(swing_spec))
    assert avr.selftest == 0
    np.testing.assert_array_equal(avr.modes, m)
    assert np.abs(avr.u - u).max() <= 1e-5
    print(f"AVR cycles per rip_step: median {np.median(avr.cycles):.0f}, max {avr.cycles.max()}")
    assert avr.cycles.max() < 80000  # a 5 ms step at 16 MHz


def test_arduino_sketch_compiles_for_uno(designs: Designs, tmp_path: Path) -> None:
    sim = SimSpec(controller="lqr", quantize=True, swingup=True, x0=HANGING)
    spec = firmware_spec(designs, sim, "lqr")
    sketch = _write(spec, tmp_path / "rip_uno", True)
    (sketch / "rip_uno.ino").write_text(sketch_ino(spec, "rip_uno"), encoding="utf-8")
    size = compile_arduino_sketch(sketch, tmp_path / "build")
    print(f"Uno sketch: {size}")
    assert size["text"] + size["data"] < 32256 and size["data"] + size["bss"] < 2048


# ---- wiring mistakes ----


@pytest.mark.parametrize(
    "mistake",
    ["swapped encoders", "flipped theta sign", "flipped alpha sign", "wrong counts per rev"],
)
def test_selftest_catches_wiring_mistakes(swing_spec: FirmwareSpec, tmp_path: Path, mistake: str) -> None:
    """The firmware's input path altered as a wiring mistake would: rip_selftest() fails.

    The self-test's sequence has theta and alpha different and nonzero at every balance sample,
    and the balance law weighs each (``Dc`` and the rates), so each mistake moves an output by
    far more than the tolerance (or changes a mode).
    """
    src = _write(swing_spec, tmp_path / "src", True)
    c = (src / "rip_controller.c").read_text()
    th = "y0 = (rip_real)theta_counts * RIP_THETA_RAD_PER_COUNT;"
    al = "a = (rip_real)alpha_counts * RIP_ALPHA_RAD_PER_COUNT;"
    assert th in c and al in c
    if mistake == "swapped encoders":
        c = c.replace(th, th.replace("theta_counts", "alpha_counts")).replace(
            al, al.replace("alpha_", "theta_")
        )
    elif mistake == "flipped theta sign":
        c = c.replace(th, "y0 = -(rip_real)theta_counts * RIP_THETA_RAD_PER_COUNT;")
    elif mistake == "flipped alpha sign":
        c = c.replace(al, "a = -(rip_real)alpha_counts * RIP_ALPHA_RAD_PER_COUNT;")
    else:  # an encoder read x2 instead of x4: half the counts per rev the design assumed
        c = c.replace(al, "a = (rip_real)alpha_counts * (2 * RIP_ALPHA_RAD_PER_COUNT);")
    (src / "rip_controller.c").write_text(c)
    host = HostController(build_host(src, tmp_path / "lib.so"), True)
    assert host.selftest() != 0


def test_pid_swingup_firmware_estimates_rates_and_catches(designs: Designs, tmp_path: Path) -> None:
    """The PID at 10 ms with swing-up carries the filtered derivative for the energy law, not reset at a
    catch; the kernel runs that filter and the swing-up every 1 ms, the firmware every 10 ms, so the runs
    differ, but both catch near 3.95 s and balance."""
    sim = SimSpec(controller="pid", quantize=True, swingup=True, x0=HANGING, duration=10.0)
    spec = firmware_spec(designs, sim, "pid", theta_limit_deg=3600.0)
    assert spec.nc == 8 and spec.reset == (False,) * 4 + (True,) * 4
    assert any("every dt = 0.001 s" in n for n in spec.notes)
    host = _host(spec, tmp_path, False)
    sil = run_sil(host.step, lambda: host.mode, designs, sim, spec.ts)
    run = simulate(designs, sim)
    assert run.balanced and sil.mode[-1] == MODE_BALANCE
    assert abs(np.argmax(sil.mode == MODE_BALANCE) * sim.dt - run.catch_times[0]) < 0.05
