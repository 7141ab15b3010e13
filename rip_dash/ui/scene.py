"""The 3D rig: base, servo motor, rotating arm and pendulum, with a tip trail.

Geometry only (the plant's ``r`` and ``L``): the arm turns by ``theta`` about
the vertical axis on top of the motor; the pendulum hangs from the arm tip and
turns by ``alpha`` about the arm's axis, ``alpha = 0`` upright and ``pi``
hanging. Positive ``alpha`` tilts the pendulum against the direction in which
a positive ``theta`` moves the tip (it lags an accelerating arm, as the
linearised model says).
"""

from __future__ import annotations

import math

import numpy as np
import viser

__all__ = ["MODE_COLORS", "Rig", "tip_positions"]

#: Pendulum colour by controller mode (0 off, 1 swing-up, 2 balance).
MODE_COLORS: tuple[tuple[int, int, int], ...] = ((150, 150, 150), (245, 158, 11), (22, 163, 74))
_MODE_TEXT = ("off", "swing-up", "balance")

BASE_HEIGHT = 0.03  # [m]
MOTOR_HEIGHT = 0.11  # [m]
PIVOT_HEIGHT = BASE_HEIGHT + MOTOR_HEIGHT + 0.02  # arm plane height above the table [m]
TRAIL_POINTS = 80


def _quat_z(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2.0), 0.0, 0.0, math.sin(angle / 2.0))


def _quat_x(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2.0), math.sin(angle / 2.0), 0.0, 0.0)


def tip_positions(theta: np.ndarray, alpha: np.ndarray, r: float, L: float) -> np.ndarray:
    """World positions of the pendulum tip, shape (N, 3) [m]."""
    theta = np.asarray(theta, dtype=float)
    alpha = np.asarray(alpha, dtype=float)
    local_y = -L * np.sin(alpha)
    local_z = L * np.cos(alpha)
    c, s = np.cos(theta), np.sin(theta)
    x = c * r - s * local_y
    y = s * r + c * local_y
    z = PIVOT_HEIGHT + local_z
    return np.stack([x, y, z], axis=1)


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
        # Software WebGL (a lecture-room laptop, CI) pays dearly for image-based lighting and
        # shadows (measured: 117 -> 50 ms a frame without the environment map): keep lights simple.
        scene.configure_environment_map(None)
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        scene.add_light_hemisphere(
            "/lights/sky", sky_color=(235, 240, 255), ground_color=(120, 110, 100), intensity=1.6
        )
        scene.add_grid("/floor", width=1.2, height=1.2, cell_size=0.05, section_size=0.25, plane="xy")
        scene.add_box(
            "/rig/base",
            color=(55, 65, 81),
            dimensions=(0.16, 0.16, BASE_HEIGHT),
            position=(0, 0, BASE_HEIGHT / 2),
        )
        scene.add_cylinder(
            "/rig/motor",
            radius=0.035,
            height=MOTOR_HEIGHT,
            color=(156, 163, 175),
            position=(0.0, 0.0, BASE_HEIGHT + MOTOR_HEIGHT / 2),
        )
        scene.add_cylinder(
            "/rig/shaft", radius=0.008, height=0.02, color=(60, 60, 60), position=(0, 0, PIVOT_HEIGHT - 0.01)
        )
        self.arm = scene.add_frame("/rig/arm", show_axes=False, position=(0.0, 0.0, PIVOT_HEIGHT))
        self.pendulum = scene.add_frame("/rig/arm/pendulum", show_axes=False, position=(r, 0.0, 0.0))
        self.label = scene.add_label("/rig/label", "", position=(0.0, 0.0, PIVOT_HEIGHT + L + 0.08))
        # Instanced dots, not line segments or a point cloud: viser compiles a new shader
        # program for those on every update (measured: 1.1 s of 6.7 s in the browser while
        # dragging a slider); moving instances only rewrites their positions.
        verts, faces = _octahedron(0.006)
        fade = np.linspace(0.0, 1.0, TRAIL_POINTS)[:, None]  # old -> new
        old, new = np.array([[254, 215, 170]]), np.array([[234, 88, 12]])
        self.trail = scene.add_batched_meshes_simple(
            "/rig/trail",
            verts,
            faces,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (TRAIL_POINTS, 1)),
            batched_positions=np.full((TRAIL_POINTS, 3), -10.0),
            batched_scales=np.linspace(0.4, 1.0, TRAIL_POINTS),
            batched_colors=(old + (new - old) * fade).astype(np.uint8),
            lod="off",
            flat_shading=True,
            cast_shadow=False,
            receive_shadow=False,
        )
        self.set_lengths(r, L)
        self.set_pose(0.0, 0.0, 2)

    def set_lengths(self, r: float, L: float) -> None:
        """(Re)draw the arm and pendulum bodies for new lengths [m]."""
        self.r, self.L = r, L
        self.scene.add_box(
            "/rig/arm/body", color=(37, 99, 235), dimensions=(r, 0.014, 0.014), position=(r / 2, 0, 0)
        )
        self.scene.add_cylinder(
            "/rig/arm/hub", radius=0.016, height=0.022, color=(30, 64, 175), position=(0.0, 0.0, 0.0)
        )
        self.pendulum.position = (r + 0.012, 0.0, 0.0)
        self.scene.add_cylinder(
            "/rig/arm/pendulum/joint",
            radius=0.01,
            height=0.03,
            color=(80, 80, 80),
            wxyz=(math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0),
        )
        self._draw_rod(max(self._mode, 0))
        self.label.position = (0.0, 0.0, PIVOT_HEIGHT + L + 0.08)

    def _draw_rod(self, mode: int) -> None:
        color = MODE_COLORS[mode]
        self.scene.add_cylinder(
            "/rig/arm/pendulum/rod", radius=0.006, height=self.L, color=color, position=(0.0, 0.0, self.L / 2)
        )
        self.scene.add_icosphere(
            "/rig/arm/pendulum/tip", radius=0.012, color=color, position=(0.0, 0.0, self.L)
        )

    def set_pose(self, theta: float, alpha: float, mode: int) -> None:
        """Pose the arm and pendulum [rad]; recolour the pendulum when the mode changes."""
        self.arm.wxyz = _quat_z(theta)
        self.pendulum.wxyz = _quat_x(alpha)
        if mode != self._mode:
            self._mode = mode
            self._draw_rod(mode)

    def set_label(self, text: str) -> None:
        """Text floating above the rig (controller, mode, time)."""
        self.label.text = text

    def set_trail(self, points: np.ndarray) -> None:
        """Dots along the recent tip positions, shape (N, 3), oldest first (fading)."""
        out = np.full((TRAIL_POINTS, 3), -10.0)  # unused dots out of sight, below the floor
        n = min(points.shape[0], TRAIL_POINTS)
        if n:
            out[TRAIL_POINTS - n :] = points[-n:]
        self.trail.batched_positions = out.astype(np.float32)

    @staticmethod
    def mode_text(mode: int) -> str:
        """Human name of a controller mode."""
        return _MODE_TEXT[mode] if 0 <= mode < len(_MODE_TEXT) else "?"


def _octahedron(radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a small octahedron (one trail dot)."""
    axes = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
    v = radius * np.array(axes, dtype=np.float32)
    tris = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    f = np.array(tris, dtype=np.uint32)
    return v, f
