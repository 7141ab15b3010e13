"""The rig emulator of ``rip-dash emulate``: the plant in real time behind the link protocol.

:mod:`~rip_dash.emulator.plant` steps the plant one device sample at a time, :mod:`~rip_dash.emulator.serve`
holds the transports (a pty or a TCP port) and the byte corruption, :mod:`~rip_dash.emulator.log` writes
the per-sample CSV and :mod:`~rip_dash.emulator.rig` runs them in real time with the firmware's device.
:func:`spawn` starts ``python -m rip_dash emulate`` as a subprocess for tests and scripts. Importing this
package imports no numba (only :func:`spawn`).
"""

from __future__ import annotations

from rip_dash.emulator.errors import EmulatorError
from rip_dash.emulator.spawn import spawn

__all__ = ["EmulatorError", "spawn"]
