"""The emulated rig in real time: the plant, the firmware's device and a transport, :class:`Emulator`.

Each sample ``k`` (deadline ``t0 + k ts`` on :func:`time.perf_counter`):

1. the bytes the host sent are read (waiting on the transport until the deadline, so a command
   reaches the device as soon as it arrives), corrupted by ``--corrupt`` and given to the device;
2. the encoders are read (:meth:`rip_dash.emulator.plant.Plant.counts`) and the device steps
   (its controller, its safety rules, its telemetry);
3. what the device queued is corrupted and written to the host;
4. the device's voltage drives the plant over the period, and the sample is logged.

The device's clock is the sample clock: ``step`` at sample ``k`` is told ``k * ts_us`` [µs] (the
board's timer as its sample interrupt sees it, so telemetry times are uniform), and bytes that
arrive before sample ``k`` are stamped with the real time of their arrival but no later than
``k * ts_us``, so the device's clock never runs backwards.

The plant's time is the sample count, not the wall clock. A sample up to :data:`CATCH_UP` late
still runs and the loop catches up, so the rig's physics and its device see one sample per period
however the machine schedules the loop (the host gets a short burst of telemetry). After a longer
stall the clock moves on instead (``t0`` advances by the stall): the rig and its device's clock
pause, so a stall of the emulator is never seen by the device as silence from the host (its
watchdog) or as time passing. A sample more than ``late_limit`` late counts
``missed_deadline()`` (armed, the device latches ``OVERRUN``), once per stall: the emulator did not
keep real time, and the rig it shows was frozen that long.

The loop asks for a real-time priority (``SCHED_FIFO``, :data:`FIFO_PRIORITY`) where the system
grants it (``realtime``); measured on a loaded 2-core machine (load 2.3 to 3.2, 10 s at 1 kHz):
without it a sample is more than 1 ms late 110 to 318 times, with it 6 times. The loop sleeps
between samples (about 10 % of a core at 1 kHz), so the priority takes nothing from other work.
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import select
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from rip_dash.emulator.errors import EmulatorError
from rip_dash.emulator.log import SampleLog
from rip_dash.emulator.plant import Plant, PlantConfig
from rip_dash.emulator.serve import Corruptor, Transport, open_transport
from rip_dash.firmware.device import Device, DeviceConfig, DeviceCounters

__all__ = [
    "CATCH_UP",
    "DEFAULT_LATE_LIMIT",
    "DEFAULT_THETA_LIMIT",
    "FIFO_PRIORITY",
    "Emulator",
    "EmulatorConfig",
    "EmulatorStats",
    "make_device",
]

#: The lateness of a sample [s] beyond which the device is told it missed its deadline. A desktop's
#: scheduler is more than a period late many times a minute under load, and stalls of 100 ms were
#: measured here (docs/emulator.md): the emulator's own timing, not the firmware's, which pausing
#: hides from the device. Only a stall the host must have noticed as a frozen rig faults it.
DEFAULT_LATE_LIMIT = 0.25
#: The most a sample may be late [s] and be caught up; beyond it the clock moves on (a pause).
CATCH_UP = 0.02
#: ``SCHED_FIFO`` priority of the loop, where the system grants one (1 is the lowest).
FIFO_PRIORITY = 10

#: The emulated rig's arm-angle limit [rad]: one turn each way. The emulated arm has no hard stop,
#: and the presets' swing-ups swing the arm up to 230 deg (qube-servo-2, simulated).
DEFAULT_THETA_LIMIT = 2.0 * math.pi


@dataclass(frozen=True)
class EmulatorConfig:
    """What ``rip-dash emulate`` runs.

    Parameters
    ----------
    plant : PlantConfig
        The plant, its sensors and the sample period.
    port : str
        ``'pty'`` or ``'tcp://127.0.0.1:PORT'`` (0: any free port).
    log : path or None
        The per-sample CSV (:mod:`rip_dash.emulator.log`).
    corrupt : float
        Probability that each byte, in each direction, is flipped, in [0, 1].
    seed : int
        Seed of the corruption (the plant's noise has ``plant.seed``).
    duration : float or None
        Run for this long [s], or until stopped.
    watchdog_ms : int
        The device's heartbeat watchdog [ms], 1 to 65535.
    theta_limit : float
        The device's arm-angle limit [rad], > 0.
    late_limit : float
        A sample later than this [s] counts as a missed deadline, at least one period (None:
        :data:`DEFAULT_LATE_LIMIT` or one period, the longer).
    realtime : bool
        Ask for a real-time priority for the loop (ignored where the system refuses it).
    """

    plant: PlantConfig = field(default_factory=PlantConfig)
    port: str = "pty"
    log: str | Path | None = None
    corrupt: float = 0.0
    seed: int = 0
    duration: float | None = None
    watchdog_ms: int = 100
    theta_limit: float = DEFAULT_THETA_LIMIT
    late_limit: float | None = None
    realtime: bool = True

    def __post_init__(self) -> None:
        d = self.duration
        if d is not None and (isinstance(d, bool) or not isinstance(d, int | float) or not 0 < d < 1e7):
            raise EmulatorError(f"--duration must be a number of seconds in (0, 1e7), got {d!r}")
        w = self.watchdog_ms
        if isinstance(w, bool) or not isinstance(w, int) or not 1 <= w <= 65535:
            raise EmulatorError(f"--watchdog-ms must be a whole number in [1, 65535], got {w!r}")
        lim = self.theta_limit
        if isinstance(lim, bool) or not isinstance(lim, int | float) or not (math.isfinite(lim) and lim > 0):
            raise EmulatorError(f"--theta-limit must be a finite number of radians > 0, got {lim!r}")
        late = self.late_limit
        if late is None:
            object.__setattr__(self, "late_limit", max(DEFAULT_LATE_LIMIT, self.plant.ts))
        elif isinstance(late, bool) or not isinstance(late, int | float) or not self.plant.ts <= late <= 10:
            raise EmulatorError(
                f"--late-limit must be in [one period = {self.plant.ts:g}, 10] s, got {late!r}"
            )


@contextlib.contextmanager
def _realtime_priority(wanted: bool) -> Iterator[bool]:
    """``SCHED_FIFO`` at :data:`FIFO_PRIORITY` for this thread while in the block, where granted
    (yields whether it was); the scheduling before is restored after."""
    if not wanted:
        yield False
        return
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
    except (AttributeError, OSError):  # not Linux, or not permitted
        yield False
        return
    try:
        yield True
    finally:
        os.sched_setscheduler(0, before[0], before[1])


def make_device(config: EmulatorConfig) -> Device:
    """The firmware's device for ``config``: its own C, built for the host
    (:class:`rip_dash.firmware.device.Device`), with the plant's period, counts and Vmax."""
    p = config.plant
    return Device(
        DeviceConfig(
            ts_us=p.ts_us,
            counts_theta=p.counts_theta,
            counts_alpha=p.counts_alpha,
            vmax=p.params.Vmax,
            theta_limit=config.theta_limit,
            watchdog_ms=config.watchdog_ms,
        )
    )


@dataclass
class EmulatorStats:
    """What a run did: samples, missed deadlines, pauses (stalls past :data:`CATCH_UP`), the
    latest sample [s], whether it ran at a
    real-time priority, hosts served, bytes in and out, bytes flipped by the corruption, and what
    the device counted (frames, CRC errors...) at the end."""

    samples: int = 0
    missed: int = 0
    pauses: int = 0
    worst_late: float = 0.0
    realtime: bool = False
    hosts: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    flipped: int = 0
    device: DeviceCounters | None = None


class Emulator:
    """The plant, the device and a transport, run in real time by :meth:`run`.

    ``transport`` and ``device`` default to :func:`open_transport` of ``config.port`` and
    :func:`make_device`. The plant's kernel is compiled (or loaded) here, so the first samples
    are on time. :attr:`port` is the port to print.
    """

    def __init__(
        self, config: EmulatorConfig, *, transport: Transport | None = None, device: Device | None = None
    ) -> None:
        self.config = config
        self.plant = Plant(config.plant)
        Plant(config.plant).step(0.0)  # compile or load the integrator now
        self.device = make_device(config) if device is None else device
        self._corrupt_in = Corruptor(config.corrupt, config.seed)
        self._corrupt_out = Corruptor(config.corrupt, config.seed + 1)
        self.transport = open_transport(config.port) if transport is None else transport
        self.port = self.transport.name
        try:
            self._log = SampleLog(config.log) if config.log is not None else None
        except EmulatorError:
            self.transport.close()
            raise
        gc.collect()  # here, before the port is printed: it takes 0.1 to 0.5 s
        gc.freeze()  # what start-up made is never collected: no long collection in the loop
        self.stats = EmulatorStats()
        #: set to a list to have :meth:`run` append each sample's lateness [s] (benchmarks)
        self.lateness: list[float] | None = None
        self._t0 = 0.0

    def _receive(self, stamp_us: int) -> None:
        data = self.transport.read()
        if data:
            self.stats.bytes_in += len(data)
            self.device.rx(self._corrupt_in(data), stamp_us & 0xFFFFFFFF)

    def _wait(self, k: int) -> float:
        """Serve the host's bytes until sample ``k``'s deadline; return how late it is [s]."""
        ts = self.config.plant.ts
        deadline = self._t0 + k * ts
        k_us = k * self.config.plant.ts_us
        while True:
            now = time.perf_counter()
            self._receive(min(int((now - self._t0) * 1e6), k_us))
            now = time.perf_counter()
            rem = deadline - now
            if rem <= 0:
                return -rem
            fd = self.transport.wait_fd()
            if fd is None:
                time.sleep(rem)
            else:
                select.select([fd], [], [], rem)

    def _sample(self, k: int) -> None:
        """Sample ``k``: the device, its bytes to the host, the plant, the log."""
        plant, dev = self.plant, self.device
        state = plant.state
        ct, ca = plant.counts()
        v = float(dev.step(ct, ca, (k * self.config.plant.ts_us) & 0xFFFFFFFF))
        out = dev.tx()
        if out:
            self.stats.bytes_out += len(out)
            self.transport.write(self._corrupt_out(out))
        va = plant.step(v)
        self.stats.samples += 1
        if self._log is not None:
            p = self.config.plant
            q_th, q_al = 2.0 * math.pi / p.counts_theta, 2.0 * math.pi / p.counts_alpha
            status = (int(dev.mode), int(dev.faults), self.stats.missed, int(self.transport.connected))
            self._log.row(k * p.ts, (ct * q_th, ca * q_al), va, state, v, status)

    def run(self, stop: Callable[[], bool] = lambda: False) -> EmulatorStats:
        """Run until ``stop()`` is true (checked every sample) or ``config.duration`` is over.

        The log is flushed and closed and the transport closed on the way out, however it ends.
        """
        p = self.config.plant
        n = None if self.config.duration is None else max(1, round(self.config.duration / p.ts))
        limit = self.config.late_limit
        behind = False  # in a stall already counted, until a sample is on time again
        with contextlib.ExitStack() as stack:
            stack.callback(self.close)
            self.stats.realtime = stack.enter_context(_realtime_priority(self.config.realtime))
            self._t0 = time.perf_counter()
            while not stop() and (n is None or self.plant.k < n):
                k = self.plant.k
                late = self._wait(k)
                if late > limit and not behind:
                    self.stats.missed += 1
                    self.device.missed_deadline()
                behind = late > p.ts and (behind or late > limit)
                if late > CATCH_UP:  # a stall: the rig pauses rather than race through it
                    self._t0 += late
                    self.stats.pauses += 1
                self.stats.worst_late = max(self.stats.worst_late, late)
                if self.lateness is not None:
                    self.lateness.append(late)
                self._sample(k)
                self.stats.hosts = self.transport.connects
        self.stats.flipped = self._corrupt_in.flipped + self._corrupt_out.flipped
        self.stats.device = self.device.counters
        return self.stats

    def close(self) -> None:
        """Flush and close the log, close the transport (again: nothing)."""
        if self._log is not None:
            self._log.close()
        self.transport.close()
