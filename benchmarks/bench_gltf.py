"""Can pygltflib replace rip_dash's own GLB writer? The same playback clip written by both, measured.

Run: ``python benchmarks/bench_gltf.py [--repeat N]``. Needs ``pygltflib``
(``pip install pygltflib``); without it the script says so and exits 0, since
rip_dash does not depend on it. Prints a Markdown table and the figures as
JSON on the last line; every figure is from this one run, the two writers
alternating call by call.

The clip is the dashboard's: :func:`rip_dash.ui.playback.scene.playback_glb` of a 10 s
energy swing-up and LQR catch (``paper`` preset, 1 kHz), from t0 = 0 at speed 1,
with the tip trail. It needs what the writer offers: meshes with one material
per colour, a node tree, a skinned mesh with per-vertex colours (the 60 trail
dots in one draw call), node animations of ``translation`` and ``rotation``
with ``LINEAR`` samplers, ``STEP`` samplers for the mode colour, and accessor
windows into one long array (the trail dots replay one tip path, offset).

``PygltflibBuilder`` below has :class:`rip_dash.ui.playback.gltf.GlbBuilder`'s methods
but builds pygltflib's document objects and lets pygltflib write the
container, and ``playback_glb`` runs unchanged with either builder. Both
outputs are decoded with an independent reader written from the glTF 2.0
specification (as ``tests/test_gltf.py`` does) and must hold the same
document: nodes, materials, meshes and their vertex data, the skin, and every
animation channel's keyframe times and values, element for element. pygltflib
must also load both files back.
"""

from __future__ import annotations

import rip_dash  # noqa: F401  (first: it sets single-threaded BLAS before numpy loads)

# isort: split
import argparse
import dataclasses
import json
import math
import statistics
import struct
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

try:
    import pygltflib as gl
except ImportError:
    gl = None

import rip_dash.ui.playback.scene as scene
from rip_dash.design import design_all
from rip_dash.plant.params import load_preset
from rip_dash.sim.simulate import SimSpec, simulate
from rip_dash.ui.playback.gltf import GlbBuilder, Mesh, srgb_to_linear

_FLOAT, _UINT, _USHORT = 5126, 5125, 5123
_COMPONENT = {np.dtype(np.uint32): _UINT, np.dtype(np.uint16): _USHORT}
_TYPES = {1: "SCALAR", 3: "VEC3", 4: "VEC4"}
_WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}
_DTYPE = {_FLOAT: np.float32, _UINT: np.uint32, _USHORT: np.uint16}
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


class PygltflibBuilder:
    """:class:`GlbBuilder`'s interface over pygltflib's document model and GLB writer."""

    def __init__(self) -> None:
        self.g = gl.GLTF2(
            asset=gl.Asset(version="2.0", generator="rip_dash"),
            scene=0,
            scenes=[gl.Scene(nodes=[0])],
            nodes=[gl.Node(name="root")],
        )
        self._bin = bytearray()
        self._material_of: dict[tuple[int, ...], int] = {}
        self._samplers: list[Any] = []
        self._channels: list[Any] = []

    def accessor(self, data: np.ndarray, *, target: int | None = None, bounds: bool = False) -> int:
        arr = np.ascontiguousarray(data)
        if arr.dtype != np.uint16:
            arr = arr.astype(np.uint32 if arr.dtype.kind in "ui" else np.float32, copy=False)
        width = 1 if arr.ndim == 1 else arr.shape[1]
        self.g.bufferViews.append(
            gl.BufferView(buffer=0, byteOffset=len(self._bin), byteLength=arr.nbytes, target=target)
        )
        self._bin += arr.tobytes()
        self._bin += b"\0" * (-len(self._bin) % 4)
        acc = gl.Accessor(
            bufferView=len(self.g.bufferViews) - 1,
            componentType=_COMPONENT.get(arr.dtype, _FLOAT),
            count=int(arr.shape[0]),
            type=_TYPES[width],
        )
        if bounds:
            flat = arr.reshape(arr.shape[0], width)
            acc.min, acc.max = flat.min(axis=0).tolist(), flat.max(axis=0).tolist()
        self.g.accessors.append(acc)
        return len(self.g.accessors) - 1

    def window(self, base: int, start: int, count: int) -> int:
        src = self.g.accessors[base]
        if start < 0 or start + count > src.count:
            raise ValueError("window outside its accessor")
        element = _WIDTH[src.type] * np.dtype(_DTYPE[src.componentType]).itemsize
        acc = dataclasses.replace(
            src, count=count, byteOffset=src.byteOffset + element * start, min=[], max=[]
        )
        self.g.accessors.append(acc)
        return len(self.g.accessors) - 1

    def _material(self, color: Sequence[int]) -> int:
        key = tuple(int(c) for c in color)
        if key not in self._material_of:
            pbr = gl.PbrMetallicRoughness(
                baseColorFactor=[*srgb_to_linear(key), 1.0], metallicFactor=0.0, roughnessFactor=1.0
            )
            self.g.materials.append(gl.Material(pbrMetallicRoughness=pbr))
            self._material_of[key] = len(self.g.materials) - 1
        return self._material_of[key]

    def mesh(self, parts: Sequence[Mesh]) -> int:
        primitives = []
        for part in parts:
            attrs = gl.Attributes(
                POSITION=self.accessor(part.vertices, target=_ARRAY_BUFFER, bounds=True),
                NORMAL=self.accessor(part.normals, target=_ARRAY_BUFFER),
            )
            idx = self.accessor(np.asarray(part.faces).ravel(), target=_ELEMENT_ARRAY_BUFFER)
            primitives.append(
                gl.Primitive(attributes=attrs, indices=idx, material=self._material(part.color))
            )
        self.g.meshes.append(gl.Mesh(primitives=primitives))
        return len(self.g.meshes) - 1

    def skinned_mesh(self, part: Mesh, colors: np.ndarray, joints: np.ndarray) -> int:
        n = part.vertices.shape[0]
        joint4 = np.zeros((n, 4), dtype=np.uint16)
        joint4[:, 0] = joints
        weight4 = np.zeros((n, 4))
        weight4[:, 0] = 1.0
        linear = np.array([srgb_to_linear(c) for c in np.asarray(colors)])
        attrs = gl.Attributes(
            POSITION=self.accessor(part.vertices, target=_ARRAY_BUFFER, bounds=True),
            NORMAL=self.accessor(part.normals, target=_ARRAY_BUFFER),
            COLOR_0=self.accessor(linear, target=_ARRAY_BUFFER),
            JOINTS_0=self.accessor(joint4, target=_ARRAY_BUFFER),
            WEIGHTS_0=self.accessor(weight4, target=_ARRAY_BUFFER),
        )
        idx = self.accessor(np.asarray(part.faces).ravel(), target=_ELEMENT_ARRAY_BUFFER)
        prim = gl.Primitive(attributes=attrs, indices=idx, material=self._material((255, 255, 255)))
        self.g.meshes.append(gl.Mesh(primitives=[prim]))
        return len(self.g.meshes) - 1

    def skin(self, joints: Sequence[int]) -> int:
        self.g.skins.append(gl.Skin(joints=[int(j) for j in joints]))
        return len(self.g.skins) - 1

    def node(
        self,
        name: str,
        *,
        parent: int = 0,
        mesh: int | None = None,
        skin: int | None = None,
        translation: Sequence[float] | None = None,
        wxyz: Sequence[float] | None = None,
        scale: Sequence[float] | None = None,
    ) -> int:
        node = gl.Node(name=name, mesh=mesh, skin=skin)
        if translation is not None:
            node.translation = [float(v) for v in translation]
        if wxyz is not None:
            w, x, y, z = (float(v) for v in wxyz)
            node.rotation = [x, y, z, w]
        if scale is not None:
            node.scale = [float(v) for v in scale]
        self.g.nodes.append(node)
        index = len(self.g.nodes) - 1
        self.g.nodes[parent].children.append(index)
        return index

    def track(self, node: int, path: str, times: int, values: int, interpolation: str = "LINEAR") -> None:
        self._samplers.append(gl.AnimationSampler(input=times, output=values, interpolation=interpolation))
        target = gl.AnimationChannelTarget(node=node, path=path)
        self._channels.append(gl.AnimationChannel(sampler=len(self._samplers) - 1, target=target))

    def to_bytes(self) -> bytes:
        if self._channels:
            self.g.animations = [
                gl.Animation(name="playback", channels=self._channels, samplers=self._samplers)
            ]
        self.g.buffers = [gl.Buffer(byteLength=len(self._bin))]
        self.g.set_binary_blob(bytes(self._bin))
        return b"".join(self.g.save_to_bytes())


# --- an independent reader (glTF 2.0 specification, as tests/test_gltf.py) ---------------------


# a material's properties that the specification defaults (section 5.19): the same whether written
_MATERIAL_DEFAULTS = {"alphaMode": "OPAQUE", "emissiveFactor": [0.0, 0.0, 0.0], "doubleSided": False}


def decode(data: bytes) -> dict[str, Any]:
    """The GLB's document with every accessor it uses replaced by its decoded array."""
    magic, version, length = struct.unpack_from("<III", data, 0)
    assert magic == 0x46546C67 and version == 2 and length == len(data)
    json_len, json_type = struct.unpack_from("<II", data, 12)
    assert json_type == 0x4E4F534A and json_len % 4 == 0
    doc = json.loads(data[20 : 20 + json_len])
    bin_len, bin_type = struct.unpack_from("<II", data, 20 + json_len)
    assert bin_type == 0x004E4942 and bin_len % 4 == 0
    blob = data[28 + json_len : 28 + json_len + bin_len]
    assert (28 + json_len) % 4 == 0  # the binary chunk's data starts aligned

    def array(index: int) -> np.ndarray:
        acc = doc["accessors"][index]
        view = doc["bufferViews"][acc["bufferView"]]
        dtype = np.dtype(_DTYPE[acc["componentType"]])
        width = _WIDTH[acc["type"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        assert start % dtype.itemsize == 0
        end = start + acc["count"] * width * dtype.itemsize
        assert end <= view.get("byteOffset", 0) + view["byteLength"] <= len(blob)
        return np.frombuffer(blob[start:end], dtype=dtype).reshape(acc["count"], width)

    nodes = [
        {k: n.get(k) for k in ("name", "mesh", "skin", "translation", "rotation", "scale")}
        | {"children": n.get("children", [])}
        for n in doc["nodes"]
    ]
    meshes = [
        [
            {
                "attributes": {k: array(v) for k, v in p["attributes"].items()},
                "indices": array(p["indices"]),
                "material": _MATERIAL_DEFAULTS | doc["materials"][p["material"]],
            }
            for p in m["primitives"]
        ]
        for m in doc.get("meshes", [])
    ]
    anim = doc["animations"][0]
    channels = []
    for ch in anim["channels"]:
        s = anim["samplers"][ch["sampler"]]
        channels.append(
            {
                "target": ch["target"],
                "interpolation": s.get("interpolation", "LINEAR"),
                "input": array(s["input"]),
                "output": array(s["output"]),
                "bounds": (doc["accessors"][s["input"]]["min"], doc["accessors"][s["input"]]["max"]),
            }
        )
    return {
        "scene": (doc["scene"], doc["scenes"]),
        "nodes": nodes,
        "meshes": meshes,
        "skins": [s["joints"] for s in doc.get("skins", [])],
        "channels": channels,
    }


def same(a: Any, b: Any, where: str = "") -> None:
    """Assert two decoded documents are equal, arrays element for element."""
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b), where
    elif isinstance(a, dict):
        assert set(a) == set(b), (where, set(a) ^ set(b))
        for k in a:
            same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            same(x, y, f"{where}[{i}]")
    else:
        assert a == b, (where, a, b)


def interleaved(fns: dict[str, Callable[[], object]], repeat: int) -> dict[str, float]:
    """Median wall time [ms] of each callable, alternating call by call."""
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeat):
        for key, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[key].append(time.perf_counter() - t)
    return {k: 1e3 * statistics.median(v) for k, v in times.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=30, help="clips per writer (default 30)")
    args = ap.parse_args()
    if gl is None:
        print("pygltflib is not installed; `pip install pygltflib` to run this comparison.")
        return

    params = load_preset("paper")
    spec = SimSpec(controller="lqr", swingup=True, x0=(0.0, math.pi, 0.0, 0.0), duration=10.0)
    run = simulate(design_all(params), spec)

    def clip(builder: type) -> Callable[[], bytes]:
        def build() -> bytes:
            scene.GlbBuilder = builder  # playback_glb looks the builder up in its module at each call
            try:
                return scene.playback_glb(run, params.r, params.L, t0=0.0, speed=1.0, trail=True)
            finally:
                scene.GlbBuilder = GlbBuilder

        return build

    ours, theirs = clip(GlbBuilder)(), clip(PygltflibBuilder)()
    same(decode(ours), decode(theirs))  # the same clip, element for element
    doc = json.loads(ours[20 : 20 + struct.unpack_from("<I", ours, 12)[0]])
    for data in (ours, theirs):  # pygltflib reads both back
        loaded = gl.GLTF2.load_from_bytes(data)
        assert len(loaded.animations[0].channels) == len(doc["animations"][0]["channels"])
        assert len(loaded.nodes) == len(doc["nodes"])

    t = interleaved({"rip_dash": clip(GlbBuilder), "pygltflib": clip(PygltflibBuilder)}, args.repeat)
    imports = []
    for _ in range(5):  # what `import pygltflib` (and its dependencies) adds to a fresh interpreter
        one = []
        for code in ("import json, struct", "import json, struct, pygltflib"):
            start = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], check=True)
            one.append(time.perf_counter() - start)
        imports.append(1e3 * (one[1] - one[0]))
    import_ms = statistics.median(imports)
    sizes = {"rip_dash": len(ours), "pygltflib": len(theirs)}
    json_kb = {
        k: struct.unpack_from("<I", v, 12)[0] / 1024 for k, v in (("rip_dash", ours), ("pygltflib", theirs))
    }
    anim = doc["animations"][0]
    print(
        f"playback clip of a 10 s run: {len(doc['nodes'])} nodes, {len(anim['channels'])} animation "
        f"channels, {len(doc['accessors'])} accessors; same document from both writers (decoded and "
        f"compared element by element); pygltflib {gl.__version__}\n"
    )
    print(f"median of {args.repeat} clips each, writers alternating\n")
    print("| writer | build clip [ms] | GLB size [kB] | of which JSON [kB] |")
    print("| --- | --- | --- | --- |")
    for k in ("rip_dash", "pygltflib"):
        print(f"| {k} | {t[k]:.1f} | {sizes[k] / 1024:.1f} | {json_kb[k]:.1f} |")
    print(f"\npygltflib / rip_dash: time {t['pygltflib'] / t['rip_dash']:.2f}x, size "
          f"{sizes['pygltflib'] / sizes['rip_dash']:.3f}x")  # fmt: skip
    print(f"importing pygltflib adds {import_ms:.0f} ms to a fresh interpreter (median of 5)")
    print(
        json.dumps(
            {
                "build_ms": t,
                "bytes": sizes,
                "json_kb": json_kb,
                "import_pygltflib_ms": import_ms,
                "pygltflib": gl.__version__,
            }
        )
    )


if __name__ == "__main__":
    sys.exit(main())
