"""The same G-buffer rendered by pyrender, a renderer we did not write, for regression tests.

pyrender draws depth only; it runs in a child process with ``PYOPENGL_PLATFORM=osmesa``
(pyrender's OSMesa path is single-sample, so depth is at pixel centres; its EGL path
multisamples) so its PyOpenGL platform never meets our moderngl contexts. Normals are
reconstructed from its depth (per axis, the neighbour with the smaller depth difference), as
a host without a normal buffer would. Differences we measure against our G-buffer are in the
README ("pyrender vs ours").
"""

from __future__ import annotations

import numpy as np

from .camera import Camera
from .gbuffer import GBuffer
from .scene import Scene


def _child(tris, cam_dict, q):
    import os
    os.environ["PYOPENGL_PLATFORM"] = "osmesa"
    import numpy as np
    if not hasattr(np, "infty"):
        np.infty = np.inf  # pyrender 0.1.45 uses the alias removed in numpy 2
    import pyrender
    import trimesh

    cam = Camera.from_dict(cam_dict)
    mesh = trimesh.Trimesh(tris.reshape(-1, 3), np.arange(len(tris) * 3).reshape(-1, 3),
                           process=False)
    sc = pyrender.Scene()
    sc.add(pyrender.Mesh.from_trimesh(mesh, smooth=False))
    if cam.orthographic:
        half = 0.5 * cam.ortho_height
        pc = pyrender.OrthographicCamera(xmag=half * cam.aspect, ymag=half, znear=cam.near,
                                         zfar=cam.far)
    else:
        pc = pyrender.PerspectiveCamera(yfov=np.radians(cam.fov_y), znear=cam.near,
                                        zfar=cam.far, aspectRatio=cam.width / cam.height)
    sc.add(pc, pose=np.linalg.inv(cam.view_matrix()))
    r = pyrender.OffscreenRenderer(cam.width, cam.height)
    try:
        depth = r.render(sc, flags=pyrender.RenderFlags.DEPTH_ONLY)
    finally:
        r.delete()
    depth = np.asarray(depth, np.float64)
    if cam.orthographic:
        # pyrender 0.1.45 linearises every depth buffer as a perspective one; an orthographic
        # buffer is linear in depth: undo its formula back to NDC z, then map that linearly
        n, f, hit = cam.near, cam.far, depth > 0
        ndc = (f + n - 2.0 * n * f / np.where(hit, depth, 1.0)) / (f - n)
        depth = np.where(hit, n + 0.5 * (ndc + 1.0) * (f - n), 0.0)
    q.put(depth.astype(np.float32))


def normals_from_depth(depth: np.ndarray, camera: Camera) -> np.ndarray:
    """View-space unit normals from linear depth (row 0 at the top), 0 where no geometry."""
    h, w = depth.shape
    p = camera.view_positions(depth)
    valid = depth > 0

    def side(axis):
        fwd = np.roll(p, -1, axis) - p
        bwd = p - np.roll(p, 1, axis)
        dfw = np.abs(np.roll(depth, -1, axis) - depth)
        dbw = np.abs(depth - np.roll(depth, 1, axis))
        okf = np.roll(valid, -1, axis)
        okb = np.roll(valid, 1, axis)
        if axis == 1:
            okf[:, -1] = False
            okb[:, 0] = False
        else:
            okf[-1] = False
            okb[0] = False
        use_f = okf & (~okb | (dfw <= dbw))
        return np.where(use_f[..., None], fwd, bwd)

    n = np.cross(side(1), side(0))   # +x right, rows go down (−y): cross gives +z facing
    ln = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)
    n = np.where((np.sum(n * p, -1) > 0)[..., None], -n, n)
    return np.where(valid[..., None], n, 0.0).astype(np.float32)


def render_pyrender_gbuffer(scene: Scene, camera: Camera, timeout: float = 120) -> GBuffer:
    """Depth by pyrender (OSMesa, in a child process) and normals reconstructed from it."""
    import json
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from .errors import DeepAOError

    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "depth.npy"
        np.savez(src, triangles=scene.triangles().astype(np.float32),
                 camera=json.dumps(camera.to_dict()))
        r = subprocess.run([sys.executable, "-m", "deepao.engine.pyrender_gbuffer", str(src),
                            str(dst)], capture_output=True, text=True, timeout=timeout)
        if r.returncode != 0 or not dst.is_file():
            raise DeepAOError(f"pyrender child failed: {r.stderr.strip()[-800:]}")
        depth = np.load(dst)
    return GBuffer(depth, normals_from_depth(depth, camera))


if __name__ == "__main__":
    import json
    import sys

    data = np.load(sys.argv[1])
    cam_dict = json.loads(str(data["camera"]))

    class _Q:
        def put(self, arr):
            np.save(sys.argv[2], arr)

    _child(data["triangles"], cam_dict, _Q())
