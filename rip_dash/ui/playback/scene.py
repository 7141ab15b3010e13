"""The 3D rig: base, servo motor, rotating arm and pendulum, with a tip trail.

Geometry only (the plant's ``r`` and ``L``): the arm turns by ``theta`` about
the vertical axis on top of the motor; the pendulum hangs from the arm tip and
turns by ``alpha`` about the arm's axis, ``alpha = 0`` upright and ``pi``
hanging. Positive ``alpha`` tilts the pendulum against the direction in which
a positive ``theta`` moves the tip (it lags an accelerating arm, as the
linearised model says).

The rig is drawn two ways from the same meshes (:func:`rig_meshes`):

* still, as viser frames posed from Python (:meth:`Rig.set_pose`), for a
  paused or finished run and while scrubbing;
* playing, as one animated GLB (:func:`playback_glb`) that the browser plays on
  its own (three.js ``AnimationMixer``). Nothing is sent per frame, so the
  animation runs at the browser's frame rate and never holds up the gains and
  plots (viser applies queued scene messages only when it renders a frame).
"""

from __future__ import annotations

import functools
import math
import threading
from collections import OrderedDict
from typing import Any

import numpy as np
import viser

from rip_dash.sim.simulate import SimResult
from rip_dash.ui.playback.gltf import GlbBuilder, Mesh

__all__ = [
    "MODE_COLORS",
    "Rig",
    "clip_glb",
    "part_glb",
    "playback_duration",
    "playback_glb",
    "rig_meshes",
    "tip_positions",
]

#: Pendulum colour by controller mode (0 off, 1 swing-up, 2 balance), sRGB.
MODE_COLORS: tuple[tuple[int, int, int], ...] = ((150, 150, 150), (245, 158, 11), (22, 163, 74))
_MODE_TEXT = ("off", "swing-up", "balance")

BASE_HEIGHT = 0.03  # [m]
MOTOR_HEIGHT = 0.11  # [m]
PIVOT_HEIGHT = BASE_HEIGHT + MOTOR_HEIGHT + 0.02  # arm plane height above the table [m]
JOINT_OFFSET = 0.012  # pendulum axis beyond the arm's end [m]
TRAIL_POINTS = 60  # dots in the tip trail
TRAIL_SPAN = 1.2  # simulated time the trail covers [s]
KEY_PERIOD = 0.01  # simulated time between animation keyframes [s]
_DOT_RADIUS = 0.006  # [m]
_TRAIL_OLD, _TRAIL_NEW = np.array([254, 215, 170]), np.array([234, 88, 12])  # sRGB
_PARKED = -1000.0  # where a clip parks the pendulum copies of the other modes [m]


def _trail_style() -> tuple[np.ndarray, np.ndarray]:
    """Size factor (N,) and sRGB colour (N, 3) of each trail dot, oldest first: small and pale to full."""
    fade = np.linspace(0.0, 1.0, TRAIL_POINTS)
    return 0.4 + 0.6 * fade, np.round(_TRAIL_OLD + (_TRAIL_NEW - _TRAIL_OLD) * fade[:, None])


def tip_positions(theta: np.ndarray, alpha: np.ndarray, r: float, L: float) -> np.ndarray:
    """World positions of the pendulum tip, shape (N, 3) [m].

    The pendulum's axis sits :data:`JOINT_OFFSET` beyond the arm's end; ``r``
    is the arm length of the model.
    """
    theta = np.asarray(theta, dtype=float)
    alpha = np.asarray(alpha, dtype=float)
    local_y = -L * np.sin(alpha)
    local_z = L * np.cos(alpha)
    c, s = np.cos(theta), np.sin(theta)
    reach = r + JOINT_OFFSET
    x = c * reach - s * local_y
    y = s * reach + c * local_y
    z = PIVOT_HEIGHT + local_z
    return np.stack([x, y, z], axis=1)


# ---------------------------------------------------------------------- meshes
def _box(size: tuple[float, float, float], color: tuple[int, int, int]) -> Mesh:
    """An axis-aligned box centred on the origin; flat faces (4 vertices each)."""
    half = np.asarray(size, dtype=float) / 2
    verts, norms, faces = [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            w = np.cross(n, u)
            base = len(verts)
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                verts.append((n + a * u + b * w) * half)
                norms.append(n)
            faces += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    return Mesh(np.array(verts), np.array(norms), np.array(faces), color)


def _cylinder(radius: float, height: float, color: tuple[int, int, int], segments: int = 24) -> Mesh:
    """A closed cylinder along z, centred on the origin."""
    ang = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(segments)], axis=1)
    h = height / 2
    side = np.concatenate([ring * radius + [0, 0, -h], ring * radius + [0, 0, h]])
    side_n = np.concatenate([ring, ring])
    i = np.arange(segments)
    j = (i + 1) % segments
    side_f = np.concatenate([np.stack([i, j, j + segments], 1), np.stack([i, j + segments, i + segments], 1)])
    verts, norms, faces = [side], [side_n], [side_f]
    for z, sign in ((-h, -1.0), (h, 1.0)):
        base = sum(len(v) for v in verts)
        cap = np.concatenate([[[0.0, 0.0, z]], ring * radius + [0, 0, z]])
        verts.append(cap)
        norms.append(np.tile([0.0, 0.0, sign], (segments + 1, 1)))
        tri = (
            np.stack([np.zeros(segments, int), 1 + i, 1 + j], 1)
            if sign > 0
            else np.stack([np.zeros(segments, int), 1 + j, 1 + i], 1)
        )
        faces.append(tri + base)
    return Mesh(np.concatenate(verts), np.concatenate(norms), np.concatenate(faces), color)


def _sphere(radius: float, color: tuple[int, int, int], rings: int = 10, segments: int = 16) -> Mesh:
    """A UV sphere centred on the origin."""
    phi = np.linspace(0.0, np.pi, rings + 1)
    ang = np.linspace(0.0, 2 * np.pi, segments + 1)
    p, a = np.meshgrid(phi, ang, indexing="ij")
    n = np.stack([np.sin(p) * np.cos(a), np.sin(p) * np.sin(a), np.cos(p)], axis=-1).reshape(-1, 3)
    faces = []
    for r_ in range(rings):
        for s in range(segments):
            k0, k1 = r_ * (segments + 1) + s, (r_ + 1) * (segments + 1) + s
            faces += [[k0, k1, k1 + 1], [k0, k1 + 1, k0 + 1]]
    return Mesh(n * radius, n, np.array(faces), color)


def _octahedron(radius: float, color: tuple[int, int, int]) -> Mesh:
    """A small octahedron (one trail dot)."""
    axes = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    tris = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    return Mesh(axes * radius, axes, np.array(tris), color)


@functools.lru_cache(maxsize=8)
def rig_meshes(r: float, L: float) -> dict[str, list[Mesh]]:
    """The rig's parts, each in the frame it moves with [m].

    Returns
    -------
    dict
        ``"fixed"`` (world frame: base, motor, shaft), ``"arm"`` (arm frame:
        origin on the motor axis at the arm's height, x along the arm) and
        ``"pendulum0"``, ``"pendulum1"``, ``"pendulum2"`` (pendulum frame:
        origin on its axis, z along the rod), one per :data:`MODE_COLORS`.
    """
    fixed = [
        _box((0.16, 0.16, BASE_HEIGHT), (55, 65, 81)).moved((0, 0, BASE_HEIGHT / 2)),
        _cylinder(0.035, MOTOR_HEIGHT, (156, 163, 175)).moved((0, 0, BASE_HEIGHT + MOTOR_HEIGHT / 2)),
        _cylinder(0.008, 0.02, (60, 60, 60)).moved((0, 0, PIVOT_HEIGHT - 0.01)),
    ]
    arm = [
        _box((r, 0.014, 0.014), (37, 99, 235)).moved((r / 2, 0, 0)),
        _cylinder(0.016, 0.022, (30, 64, 175)),
    ]
    about_y = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # joint axis along x
    joint = _cylinder(0.01, 0.03, (80, 80, 80)).rotated(about_y)
    parts: dict[str, list[Mesh]] = {"fixed": fixed, "arm": arm}
    for mode, color in enumerate(MODE_COLORS):
        parts[f"pendulum{mode}"] = [
            joint,
            _cylinder(0.006, L, color, segments=12).moved((0, 0, L / 2)),
            _sphere(0.012, color).moved((0, 0, L)),
        ]
    return parts


def _glb(parts: list[Mesh]) -> bytes:
    b = GlbBuilder()
    b.node("part", mesh=b.mesh(parts))
    return b.to_bytes()


@functools.lru_cache(maxsize=40)
def part_glb(r: float, L: float, part: str) -> bytes:
    """The GLB of one of :func:`rig_meshes`' parts (``"fixed"``, ``"arm"``, ``"pendulum0"`` ...).

    Built once per process for each (r [m], L [m], part) and shared by every session: each new
    tab's rig sends the same five bodies (issue 14: about 5 % of a new tab's server CPU).
    """
    return _glb(rig_meshes(r, L)[part])


def _quat_z(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2.0), 0.0, 0.0, math.sin(angle / 2.0))


def _quat_x(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2.0), math.sin(angle / 2.0), 0.0, 0.0)


# ---------------------------------------------------------------------- playback
def playback_glb(
    run: SimResult,
    r: float,
    L: float,
    *,
    t0: float = 0.0,
    speed: float = 1.0,
    trail: bool = True,
    lead: float = 0.25,
    hold: float = 5.0,
) -> bytes:
    """The moving rig replaying ``run`` from ``t0``, as an animated GLB.

    Parameters
    ----------
    run : SimResult
        The simulation to replay (theta = ``x[:, 0]``, alpha = ``x[:, 1]``, ``mode``).
    r, L : float
        Arm and pendulum lengths [m].
    t0 : float
        Simulated time the replay starts from [s].
    speed : float
        Simulated seconds per wall-clock second.
    trail : bool
        Include the tip trail (:data:`TRAIL_POINTS` dots over :data:`TRAIL_SPAN`).
    lead, hold : float
        Wall-clock seconds the rig rests at ``t0`` before moving and at the end
        after stopping [s]. The lead lets the browser load the clip while the
        still rig is still shown; the hold keeps the clip from looping.

    Notes
    -----
    Keyframes every :data:`KEY_PERIOD` of simulated time, linear (rotations:
    spherical linear) in between; the pendulum's colour follows the controller
    mode through step-interpolated scale keys on three coloured copies.
    """
    if speed <= 0:
        raise ValueError("speed must be positive")
    n = run.t.size
    if n == 0:
        raise ValueError("the run has no samples")
    dt = run.spec.dt
    stride = max(1, round(KEY_PERIOD / dt))
    keys = np.arange(0, n, stride)
    if keys[-1] != n - 1:
        keys = np.append(keys, n - 1)
    k0 = int(np.searchsorted(run.t[keys], t0 - 1e-12))
    k0 = min(k0, keys.size - 1)
    play = keys[k0:]
    times = lead + (run.t[play] - run.t[play[0]]) / speed
    theta, alpha = run.x[:, 0], run.x[:, 1]

    b = GlbBuilder()
    t_acc = b.accessor(times, bounds=True)
    meshes = rig_meshes(r, L)
    arm = b.node("arm", mesh=b.mesh(meshes["arm"]), translation=(0.0, 0.0, PIVOT_HEIGHT))
    half = theta[play] / 2
    zeros = np.zeros(play.size)
    b.track(arm, "rotation", t_acc, b.accessor(np.stack([zeros, zeros, np.sin(half), np.cos(half)], 1)))
    pend = b.node("pendulum", parent=arm, translation=(r + JOINT_OFFSET, 0.0, 0.0))
    half = alpha[play] / 2
    b.track(pend, "rotation", t_acc, b.accessor(np.stack([np.sin(half), zeros, zeros, np.cos(half)], 1)))

    # the pendulum's colour: one copy per mode, the others parked far below (culled)
    joint, *_ = meshes["pendulum0"]
    b.node("joint", parent=pend, mesh=b.mesh([joint]))
    modes = run.mode[play].astype(int)
    change = np.flatnonzero(np.diff(modes)) + 1
    starts = np.concatenate([[0], change])
    step_times = b.accessor(np.where(starts == 0, 0.0, times[starts]), bounds=True)
    for mode in range(len(MODE_COLORS)):
        away = np.where(modes[starts] == mode, 0.0, _PARKED)[:, None] * [0.0, 0.0, 1.0]
        node = b.node(f"pendulum{mode}", parent=pend, mesh=b.mesh(meshes[f"pendulum{mode}"][1:]))
        b.track(node, "translation", step_times, b.accessor(away), "STEP")

    if trail:  # one skinned mesh: dot j follows joint node j, which replays the tip's path late
        lag = max(1, round(TRAIL_SPAN / (TRAIL_POINTS - 1) / (dt * stride)))
        tips = tip_positions(theta[keys], alpha[keys], r, L)
        pad = (TRAIL_POINTS - 1) * lag
        path = b.accessor(np.concatenate([np.repeat(tips[:1], pad, axis=0), tips]))
        sizes, shades = _trail_style()  # j = 0: the oldest dot
        dot = _octahedron(_DOT_RADIUS, (0, 0, 0))
        nv = dot.vertices.shape[0]
        verts = np.concatenate([dot.vertices * size for size in sizes])
        faces = np.concatenate([dot.faces + j * nv for j in range(TRAIL_POINTS)])
        colors = np.repeat(shades, nv, axis=0)
        bones = []
        for j in range(TRAIL_POINTS):
            age = TRAIL_POINTS - 1 - j
            bone = b.node(f"trail{j}")
            b.track(bone, "translation", t_acc, b.window(path, pad + k0 - age * lag, play.size))
            bones.append(bone)
        dots = Mesh(verts, np.tile(dot.normals, (TRAIL_POINTS, 1)), faces, (255, 255, 255))
        b.node(
            "trail",
            mesh=b.skinned_mesh(dots, colors, np.repeat(np.arange(TRAIL_POINTS), nv)),
            skin=b.skin(bones),
        )

    # a still track that sets the clip's length: the rest at the end
    end = b.accessor(np.array([0.0, times[-1] + hold]), bounds=True)
    b.track(0, "scale", end, b.accessor(np.ones((2, 3))), "STEP")
    return b.to_bytes()


class _ClipCache:
    """The last few :func:`playback_glb` clips, by the identity of their run (thread-safe, LRU).

    Runs come from the run cache shared by every session (:mod:`rip_dash.ui.results.state`)
    and are never changed, so every tab that shows the same results (every new tab, at
    first) plays the same run: its clip is built once. An entry holds its run, so the run's
    ``id`` cannot be reused while the entry lives.
    """

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: OrderedDict[tuple[object, ...], tuple[SimResult, bytes]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, run: SimResult, r: float, L: float, options: tuple[Any, ...]) -> bytes:
        key = (id(run), r, L, *options)
        with self._lock:
            hit = self._items.get(key)
            if hit is not None and hit[0] is run:
                self._items.move_to_end(key)
                return hit[1]
        t0, speed, trail, lead, hold = options
        glb = playback_glb(run, r, L, t0=t0, speed=speed, trail=trail, lead=lead, hold=hold)
        with self._lock:
            self._items[key] = (run, glb)
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return glb


_CLIPS = _ClipCache(8)


def clip_glb(
    run: SimResult,
    r: float,
    L: float,
    *,
    t0: float = 0.0,
    speed: float = 1.0,
    trail: bool = True,
    lead: float = 0.25,
    hold: float = 5.0,
) -> bytes:
    """:func:`playback_glb`, built once for each run and options and then shared by every session.

    The same arguments as :func:`playback_glb` (``run`` is matched by identity: a run of the
    shared run cache, never changed once made). Every new tab plays the first clip of the
    same default results, so it is built once per process (issue 14: it was about 5 % of a
    new tab's server CPU).
    """
    options = (float(t0), float(speed), bool(trail), float(lead), float(hold))
    return _CLIPS.get(run, float(r), float(L), options)


def playback_duration(run: SimResult, t0: float, speed: float) -> float:
    """Wall-clock seconds a :func:`playback_glb` clip moves for (after its lead) [s]."""
    end = float(run.t[-1]) if run.t.size else 0.0
    return max(0.0, end - t0) / speed


# ---------------------------------------------------------------------- the rig
class Rig:
    """The pendulum rig in one scene (a client's or the shared one).

    Parameters
    ----------
    scene : viser.SceneApi
        Where to draw.
    r, L : float
        Arm and pendulum lengths [m].
    """

    def __init__(self, scene: viser.SceneApi, r: float, L: float) -> None:
        self.scene = scene
        self.r = r
        self.L = L
        self._mode = -1
        self.player: viser.GlbHandle | None = None
        # Software WebGL (a lecture-room laptop, CI) pays dearly for image-based lighting and
        # shadows (measured: 117 -> 50 ms a frame without the environment map): keep lights simple.
        scene.configure_environment_map(None)
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        scene.add_light_hemisphere(
            "/lights/sky", sky_color=(235, 240, 255), ground_color=(120, 110, 100), intensity=1.6
        )
        scene.add_grid("/floor", width=1.2, height=1.2, cell_size=0.05, section_size=0.25, plane="xy")
        self.arm = scene.add_frame("/rig/arm", show_axes=False, position=(0.0, 0.0, PIVOT_HEIGHT))
        self.pendulum = scene.add_frame(
            "/rig/arm/pendulum", show_axes=False, position=(r + JOINT_OFFSET, 0.0, 0.0)
        )
        self.label = scene.add_label("/rig/label", "", position=(0.0, 0.0, PIVOT_HEIGHT + L + 0.08))
        # Instanced dots, not line segments or a point cloud: viser compiles a new shader
        # program for those on every update (measured: 1.1 s of 6.7 s in the browser while
        # dragging a slider); moving instances only rewrites their positions.
        dot = _octahedron(_DOT_RADIUS, (0, 0, 0))
        sizes, shades = _trail_style()
        self.trail = scene.add_batched_meshes_simple(
            "/rig/trail",
            dot.vertices.astype(np.float32),
            dot.faces.astype(np.uint32),
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (TRAIL_POINTS, 1)),
            batched_positions=np.full((TRAIL_POINTS, 3), -10.0),
            batched_scales=sizes,
            batched_colors=shades.astype(np.uint8),
            lod="off",
            flat_shading=True,
            cast_shadow=False,
            receive_shadow=False,
        )
        self._bodies: list[viser.GlbHandle] = []
        self.set_lengths(r, L)
        self.set_pose(0.0, 0.0, 2)

    def set_lengths(self, r: float, L: float) -> None:
        """(Re)draw the rig's bodies for new lengths [m]."""
        self.r, self.L = r, L
        glb = {"cast_shadow": False, "receive_shadow": False}
        self.scene.add_glb("/rig/fixed", part_glb(r, L, "fixed"), **glb)
        self.scene.add_glb("/rig/arm/body", part_glb(r, L, "arm"), **glb)
        self.pendulum.position = (r + JOINT_OFFSET, 0.0, 0.0)
        shown = max(self._mode, 0)
        self._bodies = [
            self.scene.add_glb(
                f"/rig/arm/pendulum/body{m}", part_glb(r, L, f"pendulum{m}"), visible=m == shown, **glb
            )
            for m in range(len(MODE_COLORS))
        ]
        self.label.position = (0.0, 0.0, PIVOT_HEIGHT + L + 0.08)

    @property
    def shown_bodies(self) -> tuple[bool, ...]:
        """Whether each mode's pendulum body is visible (index: mode)."""
        return tuple(bool(body.visible) for body in self._bodies)

    def set_pose(self, theta: float, alpha: float, mode: int) -> None:
        """Pose the still arm and pendulum [rad]; recolour the pendulum when the mode changes."""
        self.arm.wxyz = _quat_z(theta)
        self.pendulum.wxyz = _quat_x(alpha)
        if mode != self._mode:
            shown = max(self._mode, 0)  # before the first pose, set_lengths shows body 0
            if shown != mode and shown < len(self._bodies):
                self._bodies[shown].visible = False
            self._mode = mode
            if 0 <= mode < len(self._bodies):
                self._bodies[mode].visible = True

    def set_label(self, text: str) -> None:
        """Text floating above the rig (controller, mode)."""
        self.label.text = text

    def set_trail(self, points: np.ndarray) -> None:
        """Dots along the recent tip positions, shape (N, 3), oldest first (fading)."""
        out = np.full((TRAIL_POINTS, 3), -10.0)  # unused dots out of sight, below the floor
        n = min(points.shape[0], TRAIL_POINTS)
        if n:
            out[TRAIL_POINTS - n :] = points[-n:]
        self.trail.batched_positions = out.astype(np.float32)

    # ------------------------------------------------------------------ playback
    def play(self, glb: bytes) -> None:
        """Show a :func:`playback_glb` clip (the browser starts it as soon as it has loaded)."""
        self.player = self.scene.add_glb("/rig/player", glb, cast_shadow=False, receive_shadow=False)

    def show_still(self, visible: bool) -> None:
        """Show or hide the still arm, pendulum and trail (hidden while a clip plays)."""
        self.arm.visible = visible
        self.trail.visible = visible

    def stop(self) -> None:
        """Remove the playing clip (call :meth:`show_still` in the same batch)."""
        if self.player is not None:
            self.player.remove()
            self.player = None

    @staticmethod
    def mode_text(mode: int) -> str:
        """Human name of a controller mode."""
        return _MODE_TEXT[mode] if 0 <= mode < len(_MODE_TEXT) else "?"
