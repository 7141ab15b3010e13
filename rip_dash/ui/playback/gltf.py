"""A small glTF 2.0 binary (GLB) writer: coloured triangle meshes, a node tree, keyframe animation.

Why the dashboard writes GLB: viser plays a GLB's animation in the browser
(three.js ``AnimationMixer``), so the 3D rig can replay a whole simulation at
the browser's own frame rate with nothing sent per frame. Streaming poses
instead puts a scene message in the browser's queue every frame, and viser
applies queued messages only when it renders a frame, so on a slow (software
WebGL) renderer the gains and plots waited behind those poses.

Only what the rig needs is written (glTF 2.0 specification, Khronos,
https://registry.khronos.org/glTF/specs/2.0/glTF-2.0.html):

* one buffer; float32 vertex attributes, uint32 indices;
* one material per colour: ``baseColorFactor`` is *linear* RGB (sRGB input is
  converted, section 3.9.2), metallic 0 and roughness 1, which is three.js's
  ``MeshStandardMaterial`` default and therefore what viser's own primitives use;
* nodes with translation / rotation / scale and children;
* a skinned mesh with per-vertex colours, one joint per vertex (section 3.7.3),
  so many small moving parts (the trail's dots) are one draw call;
* one animation whose channels drive node ``translation``, ``rotation``
  (quaternions, stored x, y, z, w) or ``scale`` with ``LINEAR`` or ``STEP``
  samplers. An output accessor may be a window into a longer array
  (:meth:`GlbBuilder.window`), so many nodes can replay one path with time
  offsets without copying it.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["GlbBuilder", "Mesh", "srgb_to_linear"]

_FLOAT, _UINT, _USHORT = 5126, 5125, 5123  # accessor component types
_COMPONENT = {np.dtype(np.uint32): _UINT, np.dtype(np.uint16): _USHORT}
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TYPES = {1: "SCALAR", 3: "VEC3", 4: "VEC4"}
_WIDTH = {name: width for width, name in _TYPES.items()}
_BYTES = {_FLOAT: 4, _UINT: 4, _USHORT: 2}  # per component
_PATH_WIDTH = {"translation": 3, "rotation": 4, "scale": 3}
_GLB_MAGIC, _JSON_CHUNK, _BIN_CHUNK = 0x46546C67, 0x4E4F534A, 0x004E4942


def srgb_to_linear(rgb: Sequence[int] | np.ndarray) -> list[float]:
    """8-bit sRGB colour to linear RGB in [0, 1] (the sRGB transfer function, IEC 61966-2-1).

    Element-wise, so an (N, 3) array of colours gives N nested lists in one call.
    """
    c = np.asarray(rgb, dtype=float) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).round(6).tolist()


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh of one colour.

    Attributes
    ----------
    vertices, normals : ndarray, shape (N, 3)
        Positions [m] and unit normals.
    faces : ndarray, shape (M, 3)
        Vertex indices of each triangle, counter-clockwise seen from outside.
    color : tuple of int
        sRGB colour, 0-255 per channel.
    """

    vertices: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    color: tuple[int, int, int]

    def moved(self, offset: Sequence[float]) -> Mesh:
        """The same mesh translated by ``offset`` [m]."""
        return Mesh(self.vertices + np.asarray(offset, dtype=float), self.normals, self.faces, self.color)

    def rotated(self, matrix: np.ndarray) -> Mesh:
        """The same mesh rotated by the 3x3 rotation ``matrix``."""
        return Mesh(self.vertices @ matrix.T, self.normals @ matrix.T, self.faces, self.color)


class GlbBuilder:
    """Collects meshes, nodes and animation tracks, then writes one GLB.

    Node 0 is the scene's root; :meth:`node` attaches every other node to a parent.
    """

    def __init__(self) -> None:
        self._bin = bytearray()
        self._views: list[dict] = []
        self._accessors: list[dict] = []
        self._materials: list[dict] = []
        self._material_of: dict[tuple[int, int, int], int] = {}
        self._meshes: list[dict] = []
        self._nodes: list[dict] = [{"name": "root"}]
        self._skins: list[dict] = []
        self._samplers: list[dict] = []
        self._channels: list[dict] = []

    # ------------------------------------------------------------------ data
    def accessor(self, data: np.ndarray, *, target: int | None = None, bounds: bool = False) -> int:
        """Store an array and return its accessor index.

        Floats are stored as float32, integers as uint32, except uint16 arrays
        (joint indices), which stay uint16.
        """
        arr = np.ascontiguousarray(data)
        if arr.dtype != np.uint16:
            arr = arr.astype(np.uint32 if arr.dtype.kind in "ui" else np.float32, copy=False)
        width = 1 if arr.ndim == 1 else arr.shape[1]
        view: dict = {"buffer": 0, "byteOffset": len(self._bin), "byteLength": arr.nbytes}
        if target is not None:
            view["target"] = target
        self._bin += arr.tobytes()
        self._bin += b"\0" * (-len(self._bin) % 4)  # every view starts 4-byte aligned
        self._views.append(view)
        acc: dict = {
            "bufferView": len(self._views) - 1,
            "componentType": _COMPONENT.get(arr.dtype, _FLOAT),
            "count": int(arr.shape[0]),
            "type": _TYPES[width],
        }
        if bounds:
            flat = arr.reshape(arr.shape[0], width)
            acc["min"] = flat.min(axis=0).tolist()
            acc["max"] = flat.max(axis=0).tolist()
        self._accessors.append(acc)
        return len(self._accessors) - 1

    def window(self, base: int, start: int, count: int) -> int:
        """An accessor over elements ``start .. start + count`` of accessor ``base`` (no copy)."""
        src = self._accessors[base]
        if start < 0 or start + count > src["count"]:
            raise ValueError("window outside its accessor")
        element = _WIDTH[src["type"]] * _BYTES[src["componentType"]]
        acc = dict(src, count=count, byteOffset=src.get("byteOffset", 0) + element * start)
        acc.pop("min", None)
        acc.pop("max", None)
        self._accessors.append(acc)
        return len(self._accessors) - 1

    def mesh(self, parts: Sequence[Mesh]) -> int:
        """One glTF mesh with a primitive (and a material) per part; returns its index."""
        primitives = []
        for part in parts:
            pos = self.accessor(part.vertices, target=_ARRAY_BUFFER, bounds=True)
            nrm = self.accessor(part.normals, target=_ARRAY_BUFFER)
            idx = self.accessor(np.asarray(part.faces).ravel(), target=_ELEMENT_ARRAY_BUFFER)
            material = self._material(part.color)
            attributes = {"POSITION": pos, "NORMAL": nrm}
            primitives.append({"attributes": attributes, "indices": idx, "material": material})
        self._meshes.append({"primitives": primitives})
        return len(self._meshes) - 1

    def skinned_mesh(self, part: Mesh, colors: np.ndarray, joints: np.ndarray) -> int:
        """A mesh whose vertex ``i`` follows joint ``joints[i]`` of a :meth:`skin`.

        ``colors`` are per-vertex sRGB (N, 3), 0-255; the material is white so
        they show as given. Vertices are in the joint's own frame.
        """
        n = part.vertices.shape[0]
        joint4 = np.zeros((n, 4), dtype=np.uint16)
        joint4[:, 0] = joints
        weight4 = np.zeros((n, 4))
        weight4[:, 0] = 1.0
        linear = np.array(srgb_to_linear(np.asarray(colors)))  # all vertices at once: 5 ms less per clip
        attributes = {
            "POSITION": self.accessor(part.vertices, target=_ARRAY_BUFFER, bounds=True),
            "NORMAL": self.accessor(part.normals, target=_ARRAY_BUFFER),
            "COLOR_0": self.accessor(linear, target=_ARRAY_BUFFER),
            "JOINTS_0": self.accessor(joint4, target=_ARRAY_BUFFER),
            "WEIGHTS_0": self.accessor(weight4, target=_ARRAY_BUFFER),
        }
        idx = self.accessor(np.asarray(part.faces).ravel(), target=_ELEMENT_ARRAY_BUFFER)
        primitive = {"attributes": attributes, "indices": idx, "material": self._material((255, 255, 255))}
        self._meshes.append({"primitives": [primitive]})
        return len(self._meshes) - 1

    def skin(self, joints: Sequence[int]) -> int:
        """A skin over the given joint nodes (identity inverse bind matrices); returns its index."""
        self._skins.append({"joints": [int(j) for j in joints]})
        return len(self._skins) - 1

    def _material(self, color: tuple[int, int, int]) -> int:
        key = tuple(int(c) for c in color)
        if key not in self._material_of:
            self._materials.append(
                {
                    "pbrMetallicRoughness": {
                        "baseColorFactor": [*srgb_to_linear(key), 1.0],
                        "metallicFactor": 0.0,
                        "roughnessFactor": 1.0,
                    }
                }
            )
            self._material_of[key] = len(self._materials) - 1
        return self._material_of[key]

    # ------------------------------------------------------------------ tree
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
        """Add a node under ``parent``; ``wxyz`` is a unit quaternion (scalar first)."""
        node: dict = {"name": name}
        if mesh is not None:
            node["mesh"] = mesh
        if skin is not None:
            node["skin"] = skin
        if translation is not None:
            node["translation"] = [float(v) for v in translation]
        if wxyz is not None:
            w, x, y, z = (float(v) for v in wxyz)
            node["rotation"] = [x, y, z, w]
        if scale is not None:
            node["scale"] = [float(v) for v in scale]
        self._nodes.append(node)
        index = len(self._nodes) - 1
        self._nodes[parent].setdefault("children", []).append(index)
        return index

    def track(self, node: int, path: str, times: int, values: int, interpolation: str = "LINEAR") -> None:
        """Animate ``path`` of ``node``: keyframe times and values are accessor indices.

        ``times`` must come from :meth:`accessor` with ``bounds=True`` (glTF needs its range);
        rotation values are quaternions stored x, y, z, w.
        """
        if path not in _PATH_WIDTH:
            raise ValueError(f"cannot animate {path!r}")
        if interpolation not in ("LINEAR", "STEP"):
            raise ValueError(f"unsupported interpolation {interpolation!r}")
        out = self._accessors[values]
        if out["type"] != _TYPES[_PATH_WIDTH[path]] or out["count"] != self._accessors[times]["count"]:
            raise ValueError(f"{path} keyframes need {_TYPES[_PATH_WIDTH[path]]} values, one per time")
        self._samplers.append({"input": times, "output": values, "interpolation": interpolation})
        self._channels.append({"sampler": len(self._samplers) - 1, "target": {"node": node, "path": path}})

    # ------------------------------------------------------------------ output
    def to_bytes(self) -> bytes:
        """The GLB container: a 12-byte header, the JSON chunk and the binary chunk."""
        doc: dict = {
            "asset": {"version": "2.0", "generator": "rip_dash"},
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": self._nodes,
            "buffers": [{"byteLength": len(self._bin)}],
            "bufferViews": self._views,
            "accessors": self._accessors,
        }
        if self._meshes:
            doc["meshes"] = self._meshes
            doc["materials"] = self._materials
        if self._skins:
            doc["skins"] = self._skins
        if self._channels:
            doc["animations"] = [{"name": "playback", "channels": self._channels, "samplers": self._samplers}]
        text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
        text += b" " * (-len(text) % 4)
        binary = bytes(self._bin)
        total = 12 + 8 + len(text) + 8 + len(binary)
        return b"".join(
            (
                struct.pack("<III", _GLB_MAGIC, 2, total),
                struct.pack("<II", len(text), _JSON_CHUNK),
                text,
                struct.pack("<II", len(binary), _BIN_CHUNK),
                binary,
            )
        )
