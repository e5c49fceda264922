"""Hosts pass what they hold: a projection (and view) matrix instead of a Camera, world-space
normals with the view matrix, a warning for normals that face away, and warm-up."""

import math
import warnings

import numpy as np
import pytest

from deepao.engine.ao_pass import AmbientOcclusion
from deepao.engine.camera import Camera
from deepao.engine.errors import InputError
from deepao.engine.camera import camera_from_matrices
from deepao.engine.projection import as_matrix4, perspective_params

glm = pytest.importorskip("glm")


def test_matrix_layouts_agree():
    p = glm.perspective(glm.radians(70.0), 4 / 3, 0.2, 50.0)
    a = as_matrix4(p)
    assert a[3, 2] == -1 and a[2, 3] != 0                    # the mathematical layout
    np.testing.assert_array_equal(as_matrix4(a.tolist()), a)
    np.testing.assert_array_equal(as_matrix4(a.T.ravel()), a)   # 16 numbers, OpenGL order
    with pytest.raises(InputError, match="4×4"):
        as_matrix4(np.eye(3))


@pytest.mark.parametrize("fov,w,h,near,far", [(50.0, 48, 40, 0.01, 100.0),
                                              (90.0, 640, 360, 0.5, 1e4)])
def test_perspective_parameters_round_trip(fov, w, h, near, far):
    cam = Camera(fov_y=fov, width=w, height=h, near=near, far=far)
    for m in (cam.projection_matrix(), glm.perspective(glm.radians(fov), w / h, near, far)):
        got = perspective_params(m, w, h)
        assert math.isclose(got["fov_y"], fov, rel_tol=1e-5)
        assert math.isclose(got["near"], near, rel_tol=1e-4)
        assert math.isclose(got["far"], far, rel_tol=1e-3)
    inf = perspective_params(glm.infinitePerspective(glm.radians(fov), w / h, near), w, h)
    assert math.isclose(inf["near"], near, rel_tol=1e-4) and inf["far"] > 1e6 * near


def test_unsupported_projections_are_refused():
    with pytest.raises(InputError, match="orthographic"):
        perspective_params(glm.ortho(-1.0, 1.0, -1.0, 1.0, 0.1, 10.0), 8, 8)
    with pytest.raises(InputError, match="off-centre"):
        perspective_params(glm.frustum(-0.1, 0.3, -0.1, 0.1, 0.1, 10.0), 8, 4)
    with pytest.raises(InputError, match="non-square pixels"):
        perspective_params(glm.perspective(1.0, 2.0, 0.1, 10.0), 10, 10)


def test_from_glm_gives_the_hosts_view():
    v = glm.lookAt(glm.vec3(1, 2, 3), glm.vec3(0, 0.5, 0), glm.vec3(0, 1, 0))
    p = glm.perspective(glm.radians(60.0), 1.5, 0.1, 100.0)
    cam = Camera.from_glm(v, p, 96, 64)
    np.testing.assert_allclose(cam.view_matrix(), np.array(v), atol=1e-6)
    np.testing.assert_allclose(cam.projection_matrix(), np.array(p), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("method", ["gtao", "deepao"])
def test_render_with_a_projection_matrix_equals_render_with_the_camera(egl_ctx, view, method):
    cam, gb = view
    ao = AmbientOcclusion(egl_ctx, method, radius=0.5)
    want = ao.render_arrays(gb.depth, gb.normal, cam)
    got = ao.render_arrays(gb.depth, gb.normal, projection=glm.perspective(
        glm.radians(cam.fov_y), cam.width / cam.height, cam.near, cam.far))
    np.testing.assert_allclose(got, want, atol=2e-5)
    with pytest.raises(InputError, match="either camera= .* or projection="):
        ao.render_arrays(gb.depth, gb.normal)
    ao.release()


@pytest.mark.parametrize("method", ["gtao", "deepao"])
def test_world_space_normals_with_the_view_matrix(egl_ctx, view, method):
    cam, gb = view
    rot = cam.basis()                                   # world -> view rotation
    world = gb.normal @ rot                             # view -> world: n_w = R^T n_v
    ao = AmbientOcclusion(egl_ctx, method, radius=0.5)
    want = ao.render_arrays(gb.depth, gb.normal, cam)
    ao.configure(normal_space="world")
    got = ao.render_arrays(gb.depth, world, cam)        # the camera gives the view
    np.testing.assert_allclose(got, want, atol=2e-4)
    got = ao.render_arrays(gb.depth, world, projection=cam.projection_matrix(),
                           view=cam.view_matrix())
    np.testing.assert_allclose(got, want, atol=2e-4)
    with pytest.raises(InputError, match="needs the view matrix"):
        ao.render_arrays(gb.depth, world, projection=cam.projection_matrix())
    with pytest.raises(InputError, match="normal_space"):
        ao.configure(normal_space="object")
    ao.release()


def test_normals_facing_away_warn_once(egl_ctx, view):
    cam, gb = view
    ao = AmbientOcclusion(egl_ctx, "gtao", radius=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ao.render_arrays(gb.depth, gb.normal, cam)      # view-space normals: no warning
    ao2 = AmbientOcclusion(egl_ctx, "gtao", radius=0.5)
    with pytest.warns(UserWarning, match="face away from the camera.*normal_space='world'"):
        ao2.render_arrays(gb.depth, -gb.normal, cam)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ao2.render_arrays(gb.depth, -gb.normal, cam)    # once per pass
    ao.release()
    ao2.release()


def test_warmup_compiles_before_the_first_frame(egl_ctx, view):
    cam, gb = view
    ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5)
    ao.warmup((cam.width, cam.height))
    programs = len(ao._programs) + ao._neural.n_passes
    assert len(ao._programs) >= 2                        # the prior's GTAO + denoise
    ao.render_arrays(gb.depth, gb.normal, cam)
    assert len(ao._programs) + ao._neural.n_passes == programs   # nothing new compiled
    # the pack's own prior passes never run here (the AO pass renders the prior): they are
    # not compiled; NeuralAO compiles them on its first run without a prior texture
    neural = ao._neural
    classical = [k for k, p in enumerate(neural.passes) if p.classical]
    assert classical and all(neural._programs[k] is None for k in classical)
    neural.run_arrays(gb.depth, gb.normal, 0.5, fov_y=cam.fov_y)
    assert all(neural._programs[k] is not None for k in classical)
    ao.release()


def test_camera_from_matrices_without_view_keeps_default_pose():
    c = camera_from_matrices(Camera(fov_y=40, width=8, height=8).projection_matrix(), 8, 8)
    assert math.isclose(c.fov_y, 40, rel_tol=1e-6) and c.width == 8
