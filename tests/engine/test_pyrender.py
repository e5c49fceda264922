"""pyrender (a renderer we did not write) feeds the AO stages; its buffers match ours."""

import numpy as np
import pytest

pytest.importorskip("pyrender")

from deepao.engine.ao_pass import AmbientOcclusion
from deepao.engine.camera import Camera
from deepao.engine.gbuffer import render_gbuffer
from deepao.engine.procedural import SceneSpec, generate
from deepao.engine.pyrender_gbuffer import normals_from_depth, render_pyrender_gbuffer


@pytest.fixture(scope="module", params=["perspective", "orthographic"])
def pair(request):
    from deepao.engine.context import create_context
    scene = generate(SceneSpec("room", 3))
    lo, hi = scene.bounds()
    eye = lo + (hi - lo) * [0.2, 0.5, 0.8]
    proj = {}
    if request.param == "orthographic":
        # from outside the room, so the near plane cuts no box (pyrender culls back faces,
        # we do not: a cut box would show its inside to us only)
        eye = (lo + hi) / 2 + (eye - (lo + hi) / 2) * 4
        proj = {"projection": "orthographic", "ortho_height": float(np.linalg.norm(hi - lo))}
    cam = Camera(eye=tuple(eye), target=tuple((lo + hi) / 2),
                 width=64, height=48, near=0.05, far=100, **proj)
    ours = render_gbuffer(create_context("egl"), scene, cam, face_normals=True)
    theirs = render_pyrender_gbuffer(scene, cam)
    return cam, ours, theirs


def test_pyrender_depth_matches_ours(pair):
    cam, ours, theirs = pair
    both = (ours.depth > 0) & (theirs.depth > 0)
    assert np.mean((ours.depth > 0) != (theirs.depth > 0)) < 0.01
    rel = np.abs(ours.depth[both] - theirs.depth[both]) / ours.depth[both]
    assert np.median(rel) < 1e-5 and np.mean(rel < 1e-3) > 0.97


def test_reconstructed_normals_match_face_normals(pair):
    cam, ours, theirs = pair
    ok = (ours.depth > 0) & (theirs.depth > 0)
    cos = np.sum(ours.normal * theirs.normal, -1)[ok]
    assert np.mean(cos > 0.999) > 0.85
    rec = normals_from_depth(ours.depth, cam)
    assert np.mean(np.sum(rec * ours.normal, -1)[ok] > 0.999) > 0.85


def test_ao_stage_runs_on_pyrender_buffers(egl_ctx, pair):
    cam, ours, theirs = pair
    for method in ("gtao", "hbao"):
        ao = AmbientOcclusion(egl_ctx, method, radius=0.5)
        a = ao.render_arrays(ours.depth, ours.normal, cam)
        b = ao.render_arrays(theirs.depth, theirs.normal, cam)
        ao.release()
        assert np.all(np.isfinite(b)) and np.mean(np.abs(a - b)) < 0.02, method
