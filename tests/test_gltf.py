"""The GLB writer and the playback clip, read back with an independent minimal glTF reader.

The reader follows the glTF 2.0 specification (container layout, accessors,
animation samplers) and shares no code with :mod:`rip_dash.ui.playback.gltf`. A real
consumer, three.js's GLTFLoader, plays the clip in ``test_browser.py``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import struct

import numpy as np
import pytest

from rip_dash.design import DesignSpec, design_all
from rip_dash.plant.params import load_preset
from rip_dash.sim.simulate import SimSpec, simulate
from rip_dash.ui.playback.gltf import GlbBuilder, Mesh, srgb_to_linear
from rip_dash.ui.playback.scene import (
    JOINT_OFFSET,
    KEY_PERIOD,
    PIVOT_HEIGHT,
    TRAIL_POINTS,
    TRAIL_SPAN,
    clip_glb,
    part_glb,
    playback_glb,
    rig_meshes,
    tip_positions,
)

_COMPONENTS = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}
_WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class Glb:
    """A parsed GLB: ``doc`` (the JSON) and ``array(accessor)``."""

    def __init__(self, data: bytes) -> None:
        magic, version, length = struct.unpack_from("<III", data, 0)
        assert magic == 0x46546C67 and version == 2 and length == len(data)
        json_len, json_type = struct.unpack_from("<II", data, 12)
        assert json_type == 0x4E4F534A and json_len % 4 == 0
        self.doc = json.loads(data[20 : 20 + json_len])
        bin_len, bin_type = struct.unpack_from("<II", data, 20 + json_len)
        assert bin_type == 0x004E4942 and bin_len % 4 == 0
        self.bin = data[28 + json_len : 28 + json_len + bin_len]
        assert len(self.bin) >= self.doc["buffers"][0]["byteLength"]

    def array(self, index: int) -> np.ndarray:
        acc = self.doc["accessors"][index]
        view = self.doc["bufferViews"][acc["bufferView"]]
        dtype = np.dtype(_COMPONENTS[acc["componentType"]])
        width = _WIDTH[acc["type"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        assert start % dtype.itemsize == 0  # alignment (spec 3.6.2.4)
        end = start + acc["count"] * width * dtype.itemsize
        assert end <= view.get("byteOffset", 0) + view["byteLength"]  # inside its buffer view
        a = np.frombuffer(self.bin[start:end], dtype=dtype)
        return a.reshape(acc["count"], width) if width > 1 else a

    def node(self, name: str) -> int:
        return next(i for i, n in enumerate(self.doc["nodes"]) if n.get("name") == name)

    def sample(self, node: int, path: str, t: float) -> np.ndarray:
        """The animated value of ``node.path`` at clip time ``t`` (clamped at both ends)."""
        anim = self.doc["animations"][0]
        ch = next(c for c in anim["channels"] if c["target"] == {"node": node, "path": path})
        sampler = anim["samplers"][ch["sampler"]]
        times, values = self.array(sampler["input"]), self.array(sampler["output"]).astype(float)
        i = int(np.searchsorted(times, t, side="right")) - 1
        if i < 0:
            return values[0]
        if i >= len(times) - 1 or sampler["interpolation"] == "STEP":
            return values[min(i, len(times) - 1)]
        u = (t - times[i]) / (times[i + 1] - times[i])
        v = (1 - u) * values[i] + u * values[i + 1]  # lerp (+ normalise: close to slerp for near keys)
        return v / np.linalg.norm(v) if path == "rotation" else v


def _rot(q_xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = q_xyzw
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@pytest.fixture(scope="module")
def swingup_run():
    """A 10 s swing-up and LQR catch (modes swing-up then balance)."""
    p = load_preset("paper")
    designs = design_all(p, DesignSpec())
    spec = SimSpec(controller="lqr", swingup=True, x0=(0.0, math.pi, 0.0, 0.0), duration=10.0)
    run = simulate(designs, spec)
    assert set(np.unique(run.mode)) == {1, 2}
    return p, run


def test_srgb_to_linear_matches_the_srgb_transfer_function() -> None:
    # IEC 61966-2-1: 0 and 255 are fixed points; 128/255 -> 0.2158605; the linear segment below 0.04045
    assert srgb_to_linear((0, 255, 128)) == pytest.approx([0.0, 1.0, 0.2158605], abs=1e-6)
    assert srgb_to_linear((10, 10, 10))[0] == pytest.approx(10 / 255 / 12.92, abs=1e-6)  # 6 decimals kept


def test_builder_writes_a_valid_container_with_windows_and_tracks() -> None:
    b = GlbBuilder()
    box = Mesh(np.eye(3), np.eye(3), np.array([[0, 1, 2]]), (255, 0, 0))
    node = b.node("n", mesh=b.mesh([box]), translation=(1, 2, 3), wxyz=(1, 0, 0, 0))
    times = b.accessor(np.array([0.0, 1.0, 2.0]), bounds=True)
    path = b.accessor(np.arange(15.0).reshape(5, 3))
    b.track(node, "translation", times, b.window(path, 2, 3))
    glb = Glb(b.to_bytes())
    doc = glb.doc
    assert doc["asset"]["version"] == "2.0" and doc["scenes"][0]["nodes"] == [0]
    assert doc["nodes"][0]["children"] == [node]
    assert doc["nodes"][node]["rotation"] == [0.0, 0.0, 0.0, 1.0]  # stored x, y, z, w
    assert doc["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"] == [1.0, 0.0, 0.0, 1.0]
    assert doc["accessors"][times]["min"] == [0.0] and doc["accessors"][times]["max"] == [2.0]
    for i in range(len(doc["accessors"])):
        glb.array(i)  # every accessor lies inside its view, aligned
    assert np.array_equal(glb.sample(node, "translation", 1.0), [9.0, 10.0, 11.0])  # elements 2..4
    assert np.array_equal(glb.sample(node, "translation", -1.0), [6.0, 7.0, 8.0])  # clamped before
    with pytest.raises(ValueError, match="outside"):
        b.window(path, 3, 3)
    with pytest.raises(ValueError, match="VEC4"):
        b.track(node, "rotation", times, b.window(path, 0, 3))


def test_clip_replays_the_tip_path_through_its_node_tree(swingup_run) -> None:
    p, run = swingup_run
    lead, speed = 0.25, 2.0
    glb = Glb(playback_glb(run, p.r, p.L, t0=0.0, speed=speed, lead=lead, hold=5.0))
    doc = glb.doc
    arm, pend = glb.node("arm"), glb.node("pendulum")
    assert doc["nodes"][arm]["translation"] == [0.0, 0.0, pytest.approx(PIVOT_HEIGHT)]
    assert doc["nodes"][pend]["translation"] == [pytest.approx(p.r + JOINT_OFFSET), 0.0, 0.0]
    # forward kinematics of the clip at keyframe times = the simulated tip (float32 precision)
    for t_sim in (0.0, 1.234, 3.0, 6.5, 10.0):
        k = round(t_sim / run.spec.dt)
        t_clip = lead + run.t[k] / speed
        if abs(run.t[k] / KEY_PERIOD - round(run.t[k] / KEY_PERIOD)) > 1e-9:
            continue  # between keys the clip interpolates
        r_arm = _rot(glb.sample(arm, "rotation", t_clip))
        r_pend = _rot(glb.sample(pend, "rotation", t_clip))
        tip = [0, 0, PIVOT_HEIGHT] + r_arm @ ([p.r + JOINT_OFFSET, 0, 0] + r_pend @ [0, 0, p.L])
        expected = tip_positions(run.x[k : k + 1, 0], run.x[k : k + 1, 1], p.r, p.L)[0]
        assert np.allclose(tip, expected, atol=1e-5), t_sim
    # before the lead is over the rig rests at the start; the clip lasts the run plus the hold
    assert np.allclose(glb.sample(pend, "rotation", 0.1), glb.sample(pend, "rotation", lead))
    root_end = glb.array(doc["animations"][0]["samplers"][-1]["input"])
    assert root_end[-1] == pytest.approx(lead + run.t[-1] / speed + 5.0)


def test_clip_trail_dots_lag_the_tip_and_mode_picks_the_colour(swingup_run) -> None:
    p, run = swingup_run
    glb = Glb(playback_glb(run, p.r, p.L, t0=2.0, speed=1.0, lead=0.0))
    stride = round(KEY_PERIOD / run.spec.dt)
    tips = tip_positions(run.x[::stride, 0], run.x[::stride, 1], p.r, p.L)
    k0 = round(2.0 / KEY_PERIOD)  # the clip starts at t0 = 2 s
    newest, oldest = glb.node(f"trail{TRAIL_POINTS - 1}"), glb.node("trail0")
    for i in (0, 50, 300):
        t = i * KEY_PERIOD
        assert np.allclose(glb.sample(newest, "translation", t), tips[k0 + i], atol=1e-6)
        # the oldest dot replays the tip a whole number of keys late, about TRAIL_SPAN
        old = glb.sample(oldest, "translation", t)
        behind = [n for n in range(200) if np.allclose(old, tips[max(k0 + i - n, 0)], atol=1e-6)]
        assert behind and abs(behind[0] * KEY_PERIOD - TRAIL_SPAN) < 0.03, behind
    # the trail is one skinned mesh over the dot nodes: one draw call
    trail = glb.doc["nodes"][glb.node("trail")]
    assert len(glb.doc["skins"][trail["skin"]]["joints"]) == TRAIL_POINTS
    # the pendulum copy of the current mode is in place, the others parked out of sight
    t_catch = run.catch_times[0]
    for t_sim, shown in ((t_catch - 0.5, 1), (t_catch + 0.5, 2)):
        offsets = [glb.sample(glb.node(f"pendulum{m}"), "translation", t_sim - 2.0)[2] for m in range(3)]
        assert offsets[shown] == 0.0
        assert all(o < -100 for m, o in enumerate(offsets) if m != shown)


def test_rig_meshes_are_closed_and_sized_to_the_plant() -> None:
    meshes = rig_meshes(0.2, 0.3)
    for parts in meshes.values():
        for m in parts:
            assert m.faces.max() < m.vertices.shape[0]
            assert np.allclose(np.linalg.norm(m.normals, axis=1), 1.0)
    arm_x = meshes["arm"][0].vertices[:, 0]
    assert arm_x.min() == pytest.approx(0.0) and arm_x.max() == pytest.approx(0.2)  # length r
    rod_z = np.concatenate([m.vertices[:, 2] for m in meshes["pendulum2"][1:2]])
    assert rod_z.min() == pytest.approx(0.0) and rod_z.max() == pytest.approx(0.3)  # length L


def test_clip_rejects_a_bad_speed(swingup_run) -> None:
    p, run = swingup_run
    with pytest.raises(ValueError, match="speed"):
        playback_glb(run, p.r, p.L, speed=0.0)


@pytest.mark.parametrize("n", [1, 2, 15])
def test_clip_of_a_short_run_is_valid(swingup_run, n: int) -> None:
    """A diverged run can end after a few samples; its clip still loads and rests at its last pose."""
    import dataclasses

    p, run = swingup_run
    short = dataclasses.replace(run, t=run.t[:n], x=run.x[:n], u=run.u[:n], mode=run.mode[:n])
    glb = Glb(playback_glb(short, p.r, p.L, t0=5.0))  # t0 beyond the end: the last pose
    for i in range(len(glb.doc["accessors"])):
        glb.array(i)
    pend = glb.node("pendulum")
    x, _, _, w = glb.sample(pend, "rotation", 100.0)
    assert math.atan2(x, w) * 2 == pytest.approx(short.x[-1, 1], abs=1e-6)


def test_shared_clips_and_bodies_equal_fresh_ones(swingup_run) -> None:
    """clip_glb and part_glb (built once, shared by every tab) give what a fresh build gives."""
    p, run = swingup_run
    shared = clip_glb(run, p.r, p.L, t0=0.5, speed=2.0, trail=True, lead=0.25, hold=5.0)
    assert shared == playback_glb(run, p.r, p.L, t0=0.5, speed=2.0, trail=True, lead=0.25, hold=5.0)
    assert clip_glb(run, p.r, p.L, t0=0.5, speed=2.0, trail=True, lead=0.25, hold=5.0) is shared
    other = clip_glb(run, p.r, p.L, t0=0.5, speed=2.0, trail=False, lead=0.25, hold=5.0)
    assert other == playback_glb(run, p.r, p.L, t0=0.5, speed=2.0, trail=False, lead=0.25, hold=5.0)
    assert other != shared
    twin = dataclasses.replace(run)  # equal arrays, another run object: never served another's clip
    assert clip_glb(twin, p.r, p.L, t0=0.5, speed=2.0, trail=True, lead=0.25, hold=5.0) is not shared
    for part, meshes in rig_meshes(p.r, p.L).items():
        fresh = GlbBuilder()
        fresh.node("part", mesh=fresh.mesh(meshes))
        assert part_glb(p.r, p.L, part) == fresh.to_bytes(), part
    assert part_glb(p.r, p.L, "arm") != part_glb(p.r * 1.5, p.L, "arm")
