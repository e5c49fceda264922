import numpy as np
import pytest
import trimesh

from deepao.engine.camera import Camera
from deepao.engine.gbuffer import render_gbuffer
from deepao.engine.procedural import SceneSpec, generate
from deepao.engine.raytrace import AOTracer
from deepao.engine.scene import Mesh, Scene, from_trimesh


def interior(mask, normal, depth):
    """Pixels whose 3×3 neighbourhood is all geometry with one normal and smooth depth."""
    h, w = mask.shape
    ok = mask.copy()
    ok[0, :] = ok[-1, :] = ok[:, 0] = ok[:, -1] = False
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            sh = np.roll(np.roll(mask, di, 0), dj, 1)
            nn = np.roll(np.roll(normal, di, 0), dj, 1)
            dd = np.roll(np.roll(depth, di, 0), dj, 1)
            ok &= sh & (np.abs(nn - normal).max(-1) < 1e-3) & (np.abs(dd - depth) < 0.05 * depth)
    return ok


@pytest.mark.parametrize("size", [(96, 80), (33, 17)])
def test_depth_and_normals_match_ray_cast(ctx, size):
    scene = generate(SceneSpec("room", seed=3, scale=1.0))
    lo, hi = scene.bounds()
    cam = Camera(eye=tuple(lo + (hi - lo) * [0.2, 0.5, 0.8]), target=tuple((lo + hi) / 2),
                 width=size[0], height=size[1], near=0.01, far=100)
    gb = render_gbuffer(ctx, scene, cam, face_normals=True)
    hits = AOTracer(scene).primary(cam)
    n_view = (hits.normal @ cam.basis().T).astype(np.float32)
    ok = interior(hits.mask, n_view, hits.depth) & (gb.depth > 0)
    assert ok.mean() > 0.5
    rel = np.abs(gb.depth[ok] - hits.depth[ok]) / hits.depth[ok]
    assert rel.max() <= 1e-4, f"max relative depth error {rel.max():.2e}"
    cos = np.sum(gb.normal[ok] * n_view[ok], -1)
    assert cos.min() > 1 - 1e-5, f"worst normal cos {cos.min()}"
    # coverage agrees except at silhouettes
    assert np.mean(gb.mask != hits.mask) < 0.02


def test_background_is_zero_and_normals_unit_facing_camera(ctx):
    scene = from_trimesh(trimesh.creation.icosphere(subdivisions=3))
    cam = Camera(eye=(0, 0, 4), target=(0, 0, 0), width=40, height=40, near=0.1, far=10)
    gb = render_gbuffer(ctx, scene, cam)
    assert gb.depth[0, 0] == 0 and np.all(gb.normal[0, 0] == 0)
    n = gb.normal[gb.mask]
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1, atol=1e-5)
    pos = cam.view_rays()[gb.mask] * gb.depth[gb.mask][:, None]
    assert np.all(np.sum(n * pos, -1) <= 0)  # facing the eye at the origin
    # centre pixel of a sphere at distance 4 sees depth 3 (radius ~1)
    assert abs(gb.depth[20, 20] - 3.0) < 0.02


def test_row_zero_is_the_top(ctx):
    # A floor below the camera shows up in the bottom rows only.
    floor = trimesh.creation.box((100, 0.1, 100))
    floor.apply_translation((0, -1, 0))
    cam = Camera(eye=(0, 0, 0), target=(0, 0, -1), width=16, height=16, near=0.1, far=1000)
    gb = render_gbuffer(ctx, from_trimesh(floor), cam)
    assert gb.mask[-1].all() and not gb.mask[0].any()


def test_authored_vs_face_normals(ctx):
    sphere = trimesh.creation.icosphere(subdivisions=1)
    smooth = Scene([Mesh("s", sphere.vertices.astype(float), sphere.faces,
                         sphere.vertex_normals.astype(np.float32))])
    cam = Camera(eye=(0, 0, 4), target=(0, 0, 0), width=64, height=64, near=0.1, far=10)
    a = render_gbuffer(ctx, smooth, cam)
    f = render_gbuffer(ctx, smooth, cam, face_normals=True)
    m = a.mask & f.mask
    # faceted normals take few distinct values; smooth ones vary per pixel
    assert len(np.unique(f.normal[m].round(4), axis=0)) < 60
    assert len(np.unique(a.normal[m].round(4), axis=0)) > 500


def test_one_by_one(ctx):
    scene = from_trimesh(trimesh.creation.box((1, 1, 1)))
    cam = Camera(eye=(0, 0, 3), target=(0, 0, 0), width=1, height=1, near=0.1, far=10)
    gb = render_gbuffer(ctx, scene, cam)
    assert gb.depth.shape == (1, 1) and abs(gb.depth[0, 0] - 2.5) < 1e-5
    np.testing.assert_allclose(gb.normal[0, 0], [0, 0, 1], atol=1e-6)
