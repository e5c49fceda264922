"""Test fixtures. Contexts come from the package's own pytest plugin (:mod:`deepao.testing`,
one per backend for the session), the one hosts use for their tests.

``ctx`` is parametrised over both headless backends (EGL and OSMesa), and fails a test when a GL
error is pending before or after it.
"""

import os
from pathlib import Path

import numpy as np
import pytest

from deepao.testing import checked, gl_context

ASSETS = Path(os.environ.get("DEEPAO_ASSETS", Path(__file__).resolve().parents[1].parent
                             / "shared" / "assets"))

def _context(backend):
    return gl_context(backend, require=330)


@pytest.fixture(params=["egl", "osmesa"])
def ctx(request):
    yield from checked(_context(request.param))


@pytest.fixture
def egl_ctx():
    yield from checked(_context("egl"))


@pytest.fixture
def assets():
    if not ASSETS.is_dir():
        pytest.skip(f"shared assets not found at {ASSETS}")
    return ASSETS


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


@pytest.fixture
def scene_and_camera(tmp_path):
    """A floor with a sphere on it (OBJ) and a 24×20 camera JSON looking at it."""
    import json
    import trimesh
    floor = trimesh.creation.box((4, 0.1, 4))
    sph = trimesh.creation.icosphere(radius=0.5)
    sph.apply_translation((0, 0.55, 0))
    p = tmp_path / "s.obj"
    trimesh.util.concatenate([floor, sph]).export(p)
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"eye": [0, 2, 3], "target": [0, 0, 0], "width": 24,
                               "height": 20, "near": 0.1, "far": 100}))
    return p, cam


@pytest.fixture
def view(egl_ctx):
    """(camera, G-buffer) of a 48×40 view into procedural room 5 (EGL)."""
    from deepao.engine.camera import Camera
    from deepao.engine.gbuffer import render_gbuffer
    from deepao.engine.procedural import SceneSpec, generate
    scene = generate(SceneSpec("room", 5))
    lo, hi = scene.bounds()
    cam = Camera(eye=tuple(lo + (hi - lo) * [0.2, 0.5, 0.8]), target=tuple((lo + hi) / 2),
                 width=48, height=40, fov_y=50.0, near=0.01, far=100)
    return cam, render_gbuffer(egl_ctx, scene, cam)
