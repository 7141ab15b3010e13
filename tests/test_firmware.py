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
from firmware_harness import HostController, avr_selftest_run, build_host

from rip_dash.cli import main
from rip_dash.design import Designs, EstimatorSpec, design_all
from rip_dash.design.compensator import Compensator, compensator
from rip_dash.firmware.adapter import SWING_ON_FILTER, compensator_fields, firmware_compensator, firmware_spec
from rip_dash.firmware.arduino import sketch_ino
from rip_dash.firmware.build import code_size, compile_arduino_sketch, cross_compile
from rip_dash.firmware.emit_c import SELFTEST_TOL_F32, c_files, selftest_counts, selftest_expected
from rip_dash.firmware.reference import MODE_BALANCE, MODE_FAULT, MODE_SWING, Reference, run_reference
from rip_dash.firmware.sil import run_sil
from rip_dash.firmware.spec import FirmwareError, FirmwareSpec
from rip_dash.plant.params import load_preset
from rip_dash.sim.angles import wrap, wrap_array
from rip_dash.sim.simulate import SimSpec, simulate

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


@pytest.mark.parametrize("controller", ["lqr", "fsf", "pid"])
def test_sil_swingup_and_catch_matches_simulate(designs: Designs, tmp_path: Path, controller: str) -> None:
    """The C controller (float64) in the loop against ``rip-dash simulate`` of the same law.

    The plant is the kernel's, bit for bit (the replay test), and so are the voltages: the
    kernel's controller runs without fast-math and sums in the firmware's order. The kernel
    used to sum under fast-math (reassociated, with FMAs): a few units in the last place,
    which the unstable upright pendulum grew to 7e-11 rad at 5 s and a few counts (3e-3 rad)
    at 10 s. The modes, the catch sample and the balanced ending are the same; the C and the
    Python reference agree bit for bit.

    The PID (10 ms on 1 ms plant samples) runs in the kernel as in the firmware: its filtered
    derivative and cascade as one compensator in every mode, the swing-up on the filter's rates
    at 10 ms, the catch at its samples zeroing the cascade's memory (``Comp.ALWAYS``,
    ``comp_reset``). On the paper plant it catches at 3.96 s and balances (the section-C plant,
    ``designs_pid``, catches on a 20 Hz filter, not on 10 Hz:
    test_pid_swingup_on_the_section_c_plant_catches_on_a_faster_filter).
    """
    sim = SimSpec(controller=controller, quantize=True, swingup=True, x0=HANGING, duration=10.0)
    spec, sil, run = _sil_pair(designs, sim, tmp_path)
    assert run.balanced and run.catch_times
    assert (run.mode == MODE_SWING).any() and sil.mode[-1] == MODE_BALANCE
    np.testing.assert_array_equal(sil.mode, run.mode)  # same catch sample, same modes throughout
    assert np.abs(sil.x[:, :2] - run.x[:, :2]).max() <= 1e-9  # measured: the same bits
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
    assert np.abs(sil64.x[:, :2] - run.x[:, :2]).max() <= 1e-9  # 10 s; measured: the same bits
    # the PID cascade at its own period (10 ms on 1 ms samples)
    simp = SimSpec(controller="pid", quantize=True, x0=FIVE_DEG, duration=10.0)
    _, silp, runp = _sil_pair(designs_pid, simp, tmp_path / "p")
    assert runp.balanced and np.all(silp.mode == MODE_BALANCE)
    assert np.abs(silp.x[:, :2] - runp.x[:, :2]).max() <= 1e-9  # 10 s; measured: the same bits
    # the delay-augmented discrete LQR (its past voltages are compensator states fed by Ec)
    qube = load_preset("qube-servo-2")
    dq = design_all(qube, designs.spec.replace(delay_samples=1))
    simd = SimSpec(controller="lqr", quantize=True, x0=FIVE_DEG, duration=5.0, counts=2048,
                   discrete=True, delay=0.001)  # fmt: skip
    _, sild, rund = _sil_pair(dq, simd, tmp_path / "d")
    assert rund.balanced and np.all(sild.mode == MODE_BALANCE)
    assert np.abs(sild.x[:, :2] - rund.x[:, :2]).max() <= 1e-9  # 5 s; measured: the same bits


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


def test_pid_swingup_firmware_is_the_simulations_compensator_with_noise(
    designs: Designs, tmp_path: Path
) -> None:
    """The PID at 10 ms with swing-up carries the filtered derivative for the energy law, not reset at a
    catch; the simulation's record is that compensator, matrix for matrix, and with measurement noise
    the C in the loop is ``simulate`` to the bit through the swing-up and the catch."""
    from rip_dash.sim.simulate import kernel_constants

    sim = SimSpec(controller="pid", quantize=True, swingup=True, x0=HANGING, duration=10.0, noise_std=5e-4,
                  seed=2)  # fmt: skip
    spec = firmware_spec(designs, sim, "pid", theta_limit_deg=3600.0)
    assert spec.nc == 8 and spec.reset == (False,) * 4 + (True,) * 4
    assert any("every dt = 0.001 s and this law every 0.01 s" in n for n in spec.notes)
    r = kernel_constants(designs.params, sim, designs)[0]
    firmware = {"comp_A": spec.Ac, "comp_B": spec.Bc, "comp_C": spec.Cc[0], "comp_D": spec.Dc[0],
                "comp_E": spec.Ec, "comp_rate_C": spec.Ce[2:], "comp_rate_D": spec.De[2:],
                "comp_x0_y": spec.x0_gain, "comp_shift": spec.wrap_gain}  # fmt: skip
    assert r["comp_n"] == spec.nc == 8  # the record's full size: no padding to strip
    for field, fw in firmware.items():
        np.testing.assert_array_equal(r[field], fw, err_msg=field)
    assert tuple(r["comp_reset"] != 0.0) == spec.reset and bool(r["comp_catch"])
    host = _host(spec, tmp_path, False)
    sil = run_sil(host.step, lambda: host.mode, designs, sim, spec.ts)
    run = simulate(designs, sim)
    assert run.balanced and run.catch_times and sil.mode[-1] == MODE_BALANCE
    np.testing.assert_array_equal(sil.mode, run.mode)
    err = np.abs(sil.x[:, :2] - run.x[:, :2]).max()
    print(f"pid swing-up with noise: C in the loop against simulate, max {err:.1e} rad over 10 s")
    assert err <= 1e-9  # measured: 0, the same bits
    bal = run.mode == MODE_BALANCE
    assert np.flatnonzero(bal[1:] & ~bal[:-1])[0] % 10 == 9  # caught at a PID sample (10 ms)


def test_pid_swingup_on_the_section_c_plant_catches_on_a_faster_filter(
    designs_pid: Designs, tmp_path: Path
) -> None:
    """The section-C plant (paper-pid), PID and swing-up: on the default 10 Hz filtered derivative
    (at the PID's 10 ms) the energy law pumps but the pendulum never comes within 30 deg of upright
    in 10 s (measured closest 35.8 deg quantised, 36.0 deg not; 5 Hz: 67.6 deg); at 20 Hz it
    catches (measured 7.24 s; 30 Hz 6.48 s, 45 Hz 6.51 s) and balances, and the C in the loop is
    ``simulate`` to the bit."""
    sim = SimSpec(controller="pid", quantize=True, swingup=True, x0=HANGING, duration=10.0)
    slow = simulate(designs_pid, sim)
    assert not slow.catch_times and (slow.mode == MODE_SWING).all()
    assert np.abs(wrap_array(slow.x[:, 1])).min() > math.radians(30.0)
    fast = sim.replace(filter_hz=20.0)
    spec, sil, run = _sil_pair(designs_pid, fast, tmp_path)
    assert any("cutoff 20 Hz" in n for n in spec.notes)
    assert run.balanced and run.catch_times and 6.0 < run.catch_times[0] < 9.0
    np.testing.assert_array_equal(sil.mode, run.mode)
    assert np.abs(sil.x[:, :2] - run.x[:, :2]).max() <= 1e-9  # measured: the same bits
    assert np.abs(wrap_array(sil.x[-1000:, 1])).max() < math.radians(2.0)


# ---- the design core's compensator, exported (issue 16) ----

ESTIMATED = ["derivative", "observer", "kalman"]


@pytest.fixture(scope="module")
def qube_delay(designs: Designs) -> Designs:
    """qube-servo-2's designs with the discrete gains made for one sample of delay."""
    return design_all(load_preset("qube-servo-2"), designs.spec.replace(delay_samples=1))


def _comp(designs: Designs, controller: str, est: str | None, how: str) -> Compensator:
    """``how``: 'continuous', 'continuous+delay' (two delay states) or 'discrete' (the design's delay)."""
    spec = EstimatorSpec(est) if est else None
    kw = {"discrete": how == "discrete", "delay": 2 if how == "continuous+delay" else None}
    return compensator(designs, controller, spec, counts=4096, noise_std=1e-4, **kw)


def _spec_of(comp: Compensator, vmax: float, window: float = 4.0) -> FirmwareSpec:
    """The firmware of ``comp`` alone; a catch window wider than pi keeps it balancing throughout."""
    return FirmwareSpec(
        name="c", ts=comp.ts, counts_theta=4096, counts_alpha=4096, vmax=vmax, theta_limit=1e6,
        catch_enter=window, catch_exit=window, **compensator_fields(comp),
    )  # fmt: skip


def _compensator_run(
    comp: Compensator,
    counts: np.ndarray,
    vmax: float,
    applied: np.ndarray | None = None,
    restart: dict[int, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``Compensator.step`` driven as a rig would: counts to angles, alpha wrapped, ``turns *
    alpha_shift`` on a wrap, started at ``initial_state(y[0])``, the saturated voltage (or
    ``applied[k]``) heard, the estimator set to ``restart[k]`` at sample ``k`` (a catch); returns
    the saturated ``u[k]`` and the states ``x_c[k+1]``."""
    q = 2.0 * math.pi / 4096
    out, states = np.empty(len(counts)), np.empty((len(counts), comp.n_states))
    x, m_prev = None, 0
    for k, (ct, ca) in enumerate(counts):
        a = float(ca) * q
        alpha = float(wrap(a))
        m = round((alpha - a) / (2.0 * math.pi))
        y = np.array([float(ct) * q, alpha])
        if x is None:
            x = comp.initial_state(y)
        elif m != m_prev:
            x = x + (m - m_prev) * comp.alpha_shift
        m_prev = m
        if restart is not None and k in restart:
            x = np.concatenate([restart[k], x[4:]])
        out[k] = min(max(comp.output(x, y), -vmax), vmax)
        x, _ = comp.step(x, y, applied=out[k] if applied is None else applied[k])
        states[k] = x
    return out, states


def _small_walk(rng: np.random.Generator, n: int) -> np.ndarray:
    """Counts near upright (a few degrees), with a stretch that turns alpha through +-pi and back."""
    th = np.clip(np.cumsum(rng.integers(-2, 3, n)), -200, 200)
    al = np.clip(np.cumsum(rng.integers(-2, 3, n)), -60, 60)
    turn = np.concatenate([np.linspace(0, 2500, n // 8), np.linspace(2500, 0, n // 8)]).astype(np.int64)
    al[n // 2 : n // 2 + turn.size] += turn  # past 2048 counts: wrapped
    return np.column_stack([th, al])


HOW = ("continuous", "continuous+delay", "discrete")
CASES = [(c, e, h) for c in ("fsf", "lqr") for e in ESTIMATED for h in HOW]


@pytest.mark.parametrize(("controller", "est", "how"), [*CASES, ("pid", None, "discrete")])
def test_firmware_step_is_the_compensators_step_on_random_sequences(
    designs: Designs, designs_pid: Designs, qube_delay: Designs, controller: str, est: str | None, how: str
) -> None:
    """The FirmwareSpec reference step and ``Compensator.step`` give the same voltages, with and
    without saturation, through wraps of alpha (the two conventions of rip_dash.firmware.adapter)."""
    d = designs_pid if controller == "pid" else (qube_delay if how == "discrete" else designs)
    comp = _comp(d, controller, est, how)
    counts = _small_walk(np.random.default_rng(3), 8000)
    for vmax in (1e6, 5.0):  # never saturated; saturated at times (the estimator hears the applied V)
        u_ref, _ = run_reference(_spec_of(comp, vmax), counts)
        u, _ = _compensator_run(comp, counts, vmax)
        assert np.abs(u_ref).max() > (1.0 if vmax > 10 else 4.99)
        np.testing.assert_allclose(u, u_ref, rtol=1e-9, atol=1e-9)  # measured up to 3e-12 V


@pytest.mark.parametrize(("controller", "est"), [(c, e) for c in ("fsf", "lqr") for e in ESTIMATED])
def test_firmware_step_is_the_compensators_step_in_the_loop(
    designs: Designs, tmp_path: Path, controller: str, est: str
) -> None:
    """Closed-loop sequences: the counts of a SIL swing-up and catch and of a noisy balance, replayed
    into ``Compensator.step`` hearing the firmware's voltage in every mode: the same states
    throughout, the same voltages in balance. The observer and the Kalman filter swing up on a
    filtered derivative beside them and restart from it at the catch (``SWING_ON_FILTER``): the
    replay restarts there from the firmware's filter state."""
    for sim in (
        SimSpec(controller=controller, quantize=True, swingup=True, x0=HANGING, duration=8.0),
        SimSpec(controller=controller, quantize=True, x0=FIVE_DEG, duration=5.0, noise_std=2e-3, seed=4),
    ):
        spec = firmware_spec(designs, sim, controller, estimator=EstimatorSpec(est), theta_limit_deg=3600.0)
        comp = firmware_compensator(designs, sim, controller, EstimatorSpec(est))
        np.testing.assert_array_equal(spec.Cc[:, : comp.n_states], comp.Cc)  # one source of truth
        np.testing.assert_array_equal(spec.Dc, comp.Dc)
        ref, seen, xs = Reference(spec), [], []

        def step(ct: int, ca: int, ref: Reference = ref, seen: list = seen, xs: list = xs) -> float:
            v = ref.step(ct, ca)
            seen.append((ct, ca, v, ref.mode))
            xs.append(list(ref.x))
            return v

        run_sil(step, lambda ref=ref: ref.mode, designs, sim, spec.ts)
        rec, xs = np.array(seen), np.array(xs)
        bal = rec[:, 3] == MODE_BALANCE
        assert bal.sum() >= 1000
        n = comp.n_states
        filtered = sim.swingup and est in SWING_ON_FILTER
        assert spec.nc == n + (4 if filtered else 0)
        catches = np.flatnonzero(bal[1:] & ~bal[:-1]) + 1
        restart = {int(k): xs[k - 1, n : n + 4] for k in catches} if filtered else None
        assert (len(catches) > 0) == bool(sim.swingup)
        u, x = _compensator_run(comp, rec[:, :2].astype(np.int64), spec.vmax, rec[:, 2], restart)
        np.testing.assert_allclose(u[bal], rec[bal, 2], rtol=1e-9, atol=1e-9)
        scale = np.maximum(1.0, np.abs(x).max(axis=0))
        assert np.all(np.abs(x - xs[:, :n]) <= 1e-9 * scale)


# ---- software in the loop for every estimator ----

SIL_CASES = [(c, e) for c in ("fsf", "lqr") for e in ESTIMATED] + [("pid", None)]


def _sil_runs(designs: Designs, sim: SimSpec, est: str | None, tmp: Path, f32: bool = False):
    """The C build (ctypes) and the Python reference, each closing ``sim``'s loop on the plant."""
    spec = firmware_spec(
        designs, sim, sim.controller, estimator=EstimatorSpec(est) if est else None, theta_limit_deg=3600.0
    )
    host = _host(spec, tmp, f32, tag=f"{sim.controller}{est}{int(sim.swingup)}")
    ref = Reference(spec)
    sil_c = run_sil(host.step, lambda: host.mode, designs, sim, spec.ts)
    sil_ref = run_sil(ref.step, lambda: ref.mode, designs, sim, spec.ts)
    return spec, sil_c, sil_ref


@pytest.mark.parametrize(("controller", "est"), SIL_CASES)
def test_sil_every_estimator_c_float64_is_the_reference(
    designs: Designs, designs_pid: Designs, tmp_path: Path, controller: str, est: str | None
) -> None:
    """10 s in the loop, through a swing-up and catch where the scenario has one (the PID balances
    from 5 deg: rip_dash's PID swing-up is test_pid_swingup_firmware_estimates_rates_and_catches):
    the C float64 build and the Python reference give the same trajectory, to 1e-9 rad (the same
    bits: the same sums in the same order)."""
    d = designs_pid if controller == "pid" else designs
    swing = controller != "pid"
    sim = SimSpec(controller=controller, quantize=True, swingup=swing, x0=HANGING if swing else FIVE_DEG,
                  duration=10.0, noise_std=5e-4, seed=2)  # fmt: skip
    _, sil_c, sil_ref = _sil_runs(d, sim, est, tmp_path)
    assert sil_c.samples == sil_ref.samples == 10001
    assert np.abs(sil_c.x[:, :2] - sil_ref.x[:, :2]).max() <= 1e-9
    np.testing.assert_array_equal(sil_c.x, sil_ref.x)  # measured: identical bits
    np.testing.assert_array_equal(sil_c.mode, sil_ref.mode)
    assert sil_c.mode[-1] == MODE_BALANCE  # the observer too: its swing-up reads the filter
    assert np.abs(wrap_array(sil_c.x[-1000:, 1])).max() < math.radians(1.0)
    if swing:
        assert (sil_c.mode == MODE_SWING).any()


@pytest.mark.parametrize(("controller", "est"), SIL_CASES)
def test_sil_every_estimator_float32_balances_from_five_degrees(
    designs: Designs, designs_pid: Designs, tmp_path: Path, controller: str, est: str | None
) -> None:
    """The float32 build in the loop against the float64 reference: within 1e-4 rad until the
    two first read different encoder counts, and balanced to the end.

    1e-4 rad over the whole 10 s is out of reach in principle, whatever the float32 arithmetic:
    its voltages differ from the float64 ones by float32 rounding (about 1e-7 relative, from
    the first sample), the state difference grows (measured 2e-6 to 2.5e-5 rad), and as soon
    as an angle passes an encoder boundary closer than that difference the two runs read
    counts one apart, a one-count step (1.5e-3 rad here) into the law; from then on they are
    two realisations of the same quantised limit cycle. The counts convert to radians as the
    float64 build's (``counts * step``; step rounded to float32 is 3e-8 relative, no count).
    Measured (paper preset, 4096 counts): first count flip at 0.18 to 0.79 s, 1e-4 left at
    0.32 to 1.38 s, max over 10 s 3.9e-3 (FSF observer) to 2.5e-2 rad (PID); asserted: 1e-4
    up to the first count flip, 0.05 rad over the run (twice the largest measured).
    """
    d = designs_pid if controller == "pid" else designs
    sim = SimSpec(controller=controller, quantize=True, x0=FIVE_DEG, duration=10.0)
    spec, sil32, sil_ref = _sil_runs(d, sim, est, tmp_path, f32=True)
    assert sil32.samples == 10001 and np.all(sil32.mode == MODE_BALANCE)
    assert np.abs(sil32.x[-2000:, 1]).max() < math.radians(1.0)
    err = np.abs(sil32.x[:, :2] - sil_ref.x[:, :2]).max(axis=1)
    q, every = 2.0 * math.pi / sim.counts, int(round(spec.ts / sim.dt))
    counts32, counts64 = (np.floor(s.x[::every, :2] / q + 0.5) for s in (sil32, sil_ref))
    flips = np.flatnonzero((counts32 != counts64).any(axis=1))
    first = flips[0] * every if flips.size else err.size
    print(f"{controller} {est}: float32 against float64, first count flip at {first * sim.dt:.3f} s, "
          f"{err[:first].max():.1e} rad before it, max {err.max():.2e} rad over 10 s")  # fmt: skip
    assert first > int(0.1 / sim.dt)  # measured: 0.18 s at the earliest
    assert err[:first].max() <= 1e-4  # measured: at most 2.5e-5 rad
    assert err.max() < 0.05


#: A fine encoder, 2^24 counts per rev (0.37 µrad a count: the most a float32 holds exactly at
#: 1 rev): with it a count flip is a 0.37 µrad step, so what the float32 build changes shows.
FINE_COUNTS = 2**24


@pytest.mark.parametrize(("controller", "est"), SIL_CASES)
def test_sil_every_estimator_float32_is_within_1e4_rad_on_a_fine_encoder(
    designs: Designs, designs_pid: Designs, tmp_path: Path, controller: str, est: str | None
) -> None:
    """Issue 16's float32 floor, the arithmetic on its own: balanced from 5 deg for 10 s, the
    float32 build within 1e-4 rad of the float64 run over the whole run. On the rig's encoder
    the runs part at the first count flip (the test above: a one-count step is 1.5e-3 rad);
    with 2^24 counts a flip is 15 bits finer than 1e-4 rad, so the float32 rounding itself,
    which the stable loop does not amplify, is what is measured. With measurement noise as on a
    rig (the same draws in both runs): without it the Kalman filter's measurement variance is a
    fine count's (1e-14 rad^2), its gain near a pure differentiator's, and float32 rounding of
    its matrices alone moved the run by 2e-4 rad (measured). Measured with it: 3.0e-7 (LQR
    derivative) to 5.0e-6 rad (PID) over 10 s, 20 times inside the floor."""
    d = designs_pid if controller == "pid" else designs
    sim = SimSpec(controller=controller, quantize=True, counts=FINE_COUNTS, x0=FIVE_DEG, duration=10.0,
                  noise_std=5e-4, seed=3)  # fmt: skip
    _, sil32, sil_ref = _sil_runs(d, sim, est, tmp_path, f32=True)
    assert sil32.samples == 10001 and np.all(sil32.mode == MODE_BALANCE)
    err = np.abs(sil32.x[:, :2] - sil_ref.x[:, :2]).max()
    print(f"{controller} {est}: float32 against float64 on 2^24 counts, max {err:.2e} rad over 10 s")
    assert err <= 1e-4


@pytest.mark.parametrize(("controller", "est"), SIL_CASES)
def test_sil_every_estimator_matches_simulate(
    designs: Designs, designs_pid: Designs, tmp_path: Path, controller: str, est: str | None
) -> None:
    """The C (float64) in the loop against ``rip-dash simulate`` of the same controller and
    estimator, to 1e-9 rad over the whole 10 s, through the swing-up and catch (the PID balances
    from 5 deg, at its own 10 ms period), with measurement noise: the plant is the kernel's bit
    for bit and the kernel's controller sums what the firmware sums, in its order, without
    fast-math (rip_dash.sim.kernel). Measured: the same bits at every sample, every case."""
    d = designs_pid if controller == "pid" else designs
    swing = controller != "pid"
    sim = SimSpec(controller=controller, quantize=True, swingup=swing, x0=HANGING if swing else FIVE_DEG,
                  duration=10.0, noise_std=5e-4, seed=2)  # fmt: skip
    run = simulate(d, sim.replace(estimator=est))
    _, sil_c, _ = _sil_runs(d, sim, est, tmp_path)
    assert sil_c.samples == run.t.size == 10001
    np.testing.assert_array_equal(sil_c.mode, run.mode)
    err = np.abs(sil_c.x[:, :2] - run.x[:, :2]).max()
    print(f"{controller} {est}: C in the loop against simulate, max {err:.1e} rad over 10 s")
    assert err <= 1e-9
    assert run.balanced and (not swing or (run.mode == MODE_SWING).any())


# ---- the catch at the law's own samples, the estimator's start at rest (issue 16's last two) ----


@pytest.fixture(scope="module")
def designs_ts(designs: Designs) -> dict[float, Designs]:
    """The paper plant's designs at ts_fb = 2 and 5 ms (the plant still steps every 1 ms)."""
    return {ts: design_all(designs.params, designs.spec.replace(ts_fb=ts)) for ts in (0.002, 0.005)}


#: (ts_fb [s], start, swing-up, controller, estimator): swung up from hanging; inside the catch
#: window (3 deg: balance from the first sample); outside it (12 deg: swings up, then caught).
SLOW_CASES = [
    (0.002, HANGING, "lqr", "kalman"),
    (0.005, HANGING, "fsf", "observer"),
    (0.002, (0.0, math.radians(3.0), 0.0, 0.0), "fsf", "kalman"),
    (0.005, (0.0, math.radians(3.0), 0.0, 0.0), "lqr", "observer"),
    (0.002, (0.0, math.radians(12.0), 0.0, 0.0), "lqr", "derivative"),
    (0.005, (0.0, math.radians(12.0), 0.0, 0.0), "fsf", "kalman"),
]


@pytest.mark.parametrize(("ts", "x0", "controller", "est"), SLOW_CASES)
def test_sil_with_a_slower_law_catches_at_its_samples_as_simulate(
    designs_ts: dict[float, Designs], tmp_path: Path, ts: float, x0: tuple, controller: str, est: str
) -> None:
    """FSF/LQR at ts_fb = 2 and 5 ms on 1 ms plant steps, with swing-up: the kernel checks the
    catch (and switches modes) at the law's own samples, as the firmware does, so the C in the
    loop is ``simulate`` to the bit, modes and catch samples included. Before, the kernel checked
    it every 1 ms: measured, the trajectories agreed but the mode sequences were 1 or 2 samples
    apart at the catch (12 deg at 2 and 5 ms, hanging at 5 ms; hanging at 2 ms happened to
    agree), and from 3 deg the observer and the Kalman filter, started at the true angles
    rather than the measured ones, were 1.5e-3 and 3.5e-3 rad apart."""
    d = designs_ts[ts]
    sim = SimSpec(controller=controller, quantize=True, swingup=True, x0=x0, duration=10.0,
                  noise_std=5e-4, seed=2, estimator=est)  # fmt: skip
    run = simulate(d, sim)
    spec, sil_c, sil_ref = _sil_runs(d, sim, est, tmp_path)
    assert spec.ts == ts and sil_c.samples == run.t.size == 10001
    assert any(f"every dt = 0.001 s and this law every {ts:g} s" in n for n in spec.notes)  # the catch too
    np.testing.assert_array_equal(sil_c.mode, run.mode)
    np.testing.assert_array_equal(sil_c.x, run.x)  # measured: the same bits
    np.testing.assert_array_equal(sil_ref.x, sil_c.x)
    every = round(ts / sim.dt)
    bal = run.mode == MODE_BALANCE
    entered = np.flatnonzero(bal[1:] & ~bal[:-1]) + 1
    assert np.all(entered % every == 0)  # caught at a sample of the law
    np.testing.assert_allclose(run.catch_times, entered[: len(run.catch_times)] * sim.dt, atol=1e-12)
    assert run.balanced
    if abs(x0[1]) < spec.catch_enter:  # inside the window: balanced from the first sample
        assert bal.all() and not run.catch_times
    else:  # outside it: swings up, then caught
        assert (run.mode == MODE_SWING).any() and run.catch_times


#: Off hanging with rates: near upright, moving. The rig's encoder, and a 2^24-count one (0.37
#: urad a count: the angles practically unquantised; the firmware reads counts either way).
MOVING = (0.02, math.radians(5.0), 0.3, -0.5)


@pytest.mark.parametrize("counts", [4096, FINE_COUNTS], ids=["4096", "2^24"])
@pytest.mark.parametrize(
    ("controller", "est"), [(c, e) for c in ("fsf", "lqr") for e in ("observer", "kalman")]
)
def test_sil_estimator_starts_at_rest_on_the_measured_angles_as_simulate(
    designs: Designs, tmp_path: Path, controller: str, est: str, counts: int
) -> None:
    """From 5 deg with nonzero rates, without swing-up (balance from the first sample): the kernel
    starts the observer and the Kalman filter as the firmware does, at rest at the first measured
    angles (``x0_gain``), not at the true x0, so the C in the loop is ``simulate`` to the bit.
    Measured before (the kernel started at the true x0): 0.27 to 0.57 rad apart over 10 s."""
    sim = SimSpec(controller=controller, quantize=True, x0=MOVING, duration=10.0, counts=counts,
                  noise_std=5e-4, seed=2, estimator=est)  # fmt: skip
    run = simulate(designs, sim)
    _, sil_c, _ = _sil_runs(designs, sim, est, tmp_path)
    assert sil_c.samples == run.t.size == 10001 and run.balanced
    assert np.all(run.mode == MODE_BALANCE)
    np.testing.assert_array_equal(sil_c.mode, run.mode)
    np.testing.assert_array_equal(sil_c.x, run.x)  # measured: the same bits


def test_sil_swing_filters_start_at_rest_too(designs: Designs, tmp_path: Path) -> None:
    """The filtered derivative (the LQR's estimator) and the PID's swing-up filter start at rest
    as well: from 4 deg with rates (inside the catch window) and from 60 deg swinging (outside
    it, caught at 2.21 s), with swing-up, the C in the loop is ``simulate`` to the bit. Measured
    before (the kernel's filters started at the true rates): 0.025 and 0.14 rad apart."""
    for controller, est, x0 in (
        ("lqr", "derivative", (0.02, math.radians(4.0), 0.3, -0.5)),
        ("pid", None, (0.0, math.radians(60.0), 0.5, 2.0)),
    ):
        sim = SimSpec(controller=controller, quantize=True, swingup=True, x0=x0, duration=10.0,
                      noise_std=5e-4, seed=2, estimator=est)  # fmt: skip
        run = simulate(designs, sim)
        _, sil_c, _ = _sil_runs(designs, sim, est, tmp_path)
        assert run.balanced, controller
        np.testing.assert_array_equal(sil_c.mode, run.mode)
        np.testing.assert_array_equal(sil_c.x, run.x)


@pytest.mark.parametrize("est", ["derivative", "observer", "kalman"])
def test_unquantised_estimator_starts_at_rest_whatever_the_true_rates(designs: Designs, est: str) -> None:
    """Without quantisation or noise the measured angles are the true ones, and still the estimate
    at the first sample is at rest (``R[0]``, the rates the law read): the controller does not know
    the true initial rates. The run balances regardless."""
    sim = SimSpec(controller="lqr", x0=MOVING, duration=5.0, estimator=est)
    run = simulate(designs, sim)
    assert run.balanced and np.all(run.mode == MODE_BALANCE)
    assert run.x[0, 2] == MOVING[2] and run.x[0, 3] == MOVING[3]
    assert np.abs(run.rate_estimate[0]).max() <= 1e-12  # the estimate: at rest
    assert np.abs(run.rate_estimate[20]).max() > 0.1  # then it learns the motion


# ---- export --estimator: the options and bad input ----


def _export(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    rc = main(["export", *args])
    return rc, capsys.readouterr().err


def test_export_estimator_options_reach_the_files(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    for est, extra, needle in (
        ("derivative", ["--filter-hz", "7"], "filtered derivative (cutoff 7 Hz)"),
        ("observer", ["--observer-speed", "3"], "observer (poles 3x"),
        ("kalman", ["--process-noise", "0.04"], "Kalman filter (Q = 0.04 V^2"),
    ):
        out = tmp_path / est
        rc, err = _export(capsys, "--format", "c", "--quantize", "--estimator", est, *extra, "-o", str(out))
        assert rc == 0, err
        assert needle in (out / "rip_controller.h").read_text()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--estimator", "true"], "simulation-only"),
        (["--estimator", "kalman", "--process-noise", "-1"], "process_noise must be in"),
        (["--estimator", "kalman", "--noise=-1e-3"], "noise_std must be >= 0"),
        (["--estimator", "observer", "--ts-fb", "0.2"], "above the Nyquist limit"),
        (["--estimator", "derivative", "--filter-hz", "600"], "Nyquist frequency"),
        (["--format", "arduino", "--estimator", "true"], "simulation-only"),
        (["--format", "m", "--estimator", "true"], "simulation-only"),
        (["--format", "py", "--estimator", "observer", "--ts-fb", "0.2"], "above the Nyquist limit"),
    ],
)
def test_export_estimator_bad_input_is_one_line_and_exit_2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, args: list[str], message: str
) -> None:
    fmt = [] if "--format" in args else ["--format", "c"]
    rc, err = _export(capsys, *fmt, *args, "-o", str(tmp_path / "rip_out"))
    assert rc == 2 and message in err and err.count("\n") == 1, err
    assert not (tmp_path / "rip_out" / "rip_controller.c").exists()


def test_export_observer_on_an_unobservable_plant_is_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No preset is unobservable from its angles (C = [I 0] sees every state of the Furuta plant), so
    the plant is made so by the observability test's verdict: the estimator's typed error reaches the
    command line as one line."""
    import rip_dash.design.estimators as estimators

    monkeypatch.setattr(estimators, "observable", lambda *_a, **_k: False)
    for est in ("observer", "kalman"):
        rc, err = _export(capsys, "--format", "c", "--estimator", est, "-o", str(tmp_path / est))
        assert rc == 2 and "not observable from the angles" in err and err.count("\n") == 1, err
