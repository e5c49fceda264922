"""Scenes: triangle meshes in world space, loaded through trimesh or built in code.

A :class:`Scene` is the single input of the G-buffer pass and of the ground-truth tracer, so both
see the same triangles. Meshes keep their authored vertex normals when the asset has them
(``normals`` is None otherwise, and face normals are used).

This module reads geometry only: it knows nothing of cameras, GL or AO.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .optional import require

# the procedural scene kinds (:mod:`.procedural` builds them); here, with the scene types, so that
# recipes can check a kind without importing the mesh library
PROCEDURAL_KINDS = ("room", "corridor", "atrium", "stairs", "terrain", "clutter")

SUPPORTED = (".obj", ".ply", ".stl", ".off", ".gltf", ".glb")


@dataclass
class Mesh:
    """One triangle mesh in world space."""
    name: str
    vertices: np.ndarray           # V×3 float64
    faces: np.ndarray              # F×3 int64
    normals: np.ndarray | None = None  # V×3 float32 authored normals, or None

    def triangles(self) -> np.ndarray:
        return self.vertices[self.faces]


@dataclass
class Scene:
    meshes: list[Mesh]
    name: str = "scene"
    info: dict = field(default_factory=dict)  # how the scene was made (path, generator, seed…)

    def __post_init__(self):
        if not self.meshes:
            raise InputError(f"scene {self.name!r} has no triangles")

    @property
    def n_triangles(self) -> int:
        return sum(len(m.faces) for m in self.meshes)

    def triangles(self) -> np.ndarray:
        """All triangles, F×3×3 float64."""
        return np.concatenate([m.triangles() for m in self.meshes])

    def bounds(self) -> np.ndarray:
        v = np.concatenate([m.vertices for m in self.meshes])
        return np.stack([v.min(0), v.max(0)])

    @property
    def diagonal(self) -> float:
        lo, hi = self.bounds()
        return float(np.linalg.norm(hi - lo))

    def transformed(self, scale: float = 1.0, offset=(0.0, 0.0, 0.0)) -> "Scene":
        """A copy scaled about the origin then translated (normals unchanged)."""
        off = np.asarray(offset, np.float64)
        return Scene([Mesh(m.name, m.vertices * scale + off, m.faces, m.normals)
                      for m in self.meshes], self.name, dict(self.info, scale=scale))


def _authored_normals(mesh) -> np.ndarray | None:
    cache = getattr(mesh, "_cache", None)
    try:
        n = cache.cache.get("vertex_normals") if cache is not None else None
    except AttributeError:
        n = None
    if n is None or len(n) != len(mesh.vertices):
        return None
    return np.asarray(n, np.float64)


def from_trimesh(obj, name: str = "scene", info: dict | None = None) -> Scene:
    """Convert a ``trimesh.Trimesh`` or ``trimesh.Scene`` (transforms applied) into a Scene."""
    trimesh = require("trimesh", "scene files")

    meshes: list[Mesh] = []
    if isinstance(obj, trimesh.Trimesh):
        items = [(name, obj, np.eye(4))]
    elif isinstance(obj, trimesh.Scene):
        items = []
        for node in obj.graph.nodes_geometry:
            transform, geom_name = obj.graph[node]
            items.append((str(node), obj.geometry[geom_name], transform))
    else:
        raise InputError(f"{name}: expected a trimesh Trimesh or Scene, got {type(obj).__name__}")
    for node, geom, transform in items:
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue  # point clouds, paths: no surfaces to occlude
        v = np.asarray(geom.vertices, np.float64)
        f = np.asarray(geom.faces, np.int64)
        v = v @ transform[:3, :3].T + transform[:3, 3]
        n = _authored_normals(geom)
        if n is not None:
            nm = np.linalg.inv(transform[:3, :3]).T
            n = n @ nm.T
            ln = np.linalg.norm(n, axis=1, keepdims=True)
            n = np.where(ln > 0, n / np.where(ln > 0, ln, 1), 0).astype(np.float32)
            if np.linalg.det(transform[:3, :3]) < 0:
                f = f[:, ::-1].copy()
        meshes.append(Mesh(node, v, f, n))
    if not meshes:
        raise InputError(f"{name}: no triangle meshes found")
    return Scene(meshes, name, dict(info or {}))


def load_scene(path) -> Scene:
    """Load OBJ/PLY/STL/OFF/glTF/GLB into one Scene, keeping authored normals.

    Raises:
        InputError: the file is missing, of an unsupported type, unreadable or has no triangles.
    """
    trimesh = require("trimesh", "loading scene files")

    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: scene file does not exist")
    if path.suffix.lower() not in SUPPORTED:
        raise InputError(f"{path}: unsupported scene format {path.suffix!r}; expected one of "
                         + ", ".join(SUPPORTED))
    try:
        obj = trimesh.load(str(path), force="scene", process=False)
    except Exception as exc:  # trimesh raises many types for damaged files
        raise InputError(f"{path}: could not load scene ({type(exc).__name__}: {exc})") from exc
    try:
        scene = from_trimesh(obj, name=path.stem, info={"source": str(path)})
    except InputError as exc:
        raise InputError(f"{path}: {str(exc).split(': ', 1)[-1]}") from None
    tri = scene.triangles()
    if not np.all(np.isfinite(tri)):
        raise InputError(f"{path}: vertex positions contain NaN or Inf")
    return scene
