import numpy as np
import pytest
import trimesh

from deepao.engine.camera import Camera
from deepao.engine.errors import InputError
from deepao.engine.raytrace import AOTracer, sample_tables
from deepao.engine.scene import from_trimesh


def tracer_of(*meshes):
    return AOTracer(from_trimesh(trimesh.util.concatenate(meshes)))


def points_on(tracer, p, n):
    return np.asarray(p, float) - tracer.centre, np.asarray(n, float)


def test_cosine_weighted_tables(rng):
    t = sample_tables(4096, rng, 2).astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(t, axis=-1), 1, atol=1e-6)
    assert np.all(t[..., 2] >= 0)
    # E[cos θ] under cosine weighting is 2/3
    assert abs(t[..., 2].mean() - 2 / 3) < 2e-3


def test_open_plane_is_one():
    plane = trimesh.creation.box((100, 0.01, 100))
    tr = tracer_of(plane)
    p, n = points_on(tr, [[0, 0.005, 0], [3, 0.005, -7]], [[0, 1, 0], [0, 1, 0]])
    assert np.all(tr.ambient_occlusion(p, n, radius=1e6, rays=1024) == 1.0)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_floor_beside_infinite_wall_is_half(scale):
    floor = trimesh.creation.box((1e4, 1, 1e4))
    floor.apply_translation((0, -0.5, 0))
    wall = trimesh.creation.box((1, 1e4, 1e4))
    wall.apply_translation((-0.5, 0, 0))      # wall face at x = 0
    tr = tracer_of(floor, wall)
    tr = AOTracer(tr.scene.transformed(scale))
    p, n = points_on(tr, [[1e-3 * scale, 0, 0]], [[0, 1, 0]])
    ao = tr.ambient_occlusion(p, n, radius=np.inf, rays=16384)
    assert abs(ao[0] - 0.5) < 0.01, ao


def test_closed_box_is_zero():
    box = trimesh.creation.box((2, 2, 2))
    tr = tracer_of(box)
    p, n = points_on(tr, [[0, -1, 0], [0.3, 0.99, 0.1]], [[0, 1, 0], [0, -1, 0]])
    assert np.all(tr.ambient_occlusion(p, n, radius=10, rays=512) == 0.0)


def test_radius_limits_occlusion():
    box = trimesh.creation.box((2, 2, 2))
    tr = tracer_of(box)
    p, n = points_on(tr, [[0, -1, 0]], [[0, 1, 0]])
    assert tr.ambient_occlusion(p, n, radius=0.5, rays=512)[0] > 0.9  # walls 1 away, ceiling 2


def test_deterministic_for_seed_and_differs_across_seeds():
    scene = from_trimesh(trimesh.creation.box((4, 0.1, 4)))
    sph = trimesh.creation.icosphere(radius=0.5)
    sph.apply_translation((0, 0.55, 0))
    tr = tracer_of(scene.meshes and trimesh.creation.box((4, 0.1, 4)), sph)
    cam = Camera(eye=(0, 2, 3), target=(0, 0, 0), width=48, height=40, near=0.1, far=100)
    _, a = tr.render(cam, 1.0, 64, seed=7)
    _, b = AOTracer(tr.scene).render(cam, 1.0, 64, seed=7)
    _, c = tr.render(cam, 1.0, 64, seed=8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.min() < 0.8 and np.all((a >= 0) & (a <= 1))


def test_scaling_scene_and_radius_leaves_ao_unchanged():
    floor = trimesh.creation.box((4, 0.1, 4))
    sph = trimesh.creation.icosphere(radius=0.5)
    sph.apply_translation((0, 0.5, 0))
    base = tracer_of(floor, sph).scene
    cam = Camera(eye=(0, 2, 3), target=(0, 0, 0), width=32, height=32, near=0.1, far=100)
    _, a = AOTracer(base).render(cam, 1.0, 128, seed=1)
    s = 1000.0
    cam2 = Camera(eye=(0, 2 * s, 3 * s), target=(0, 0, 0), width=32, height=32, near=0.1 * s,
                  far=100 * s)
    _, b = AOTracer(base.transformed(s)).render(cam2, s, 128, seed=1)
    assert np.mean(np.abs(a - b)) < 2e-3


def test_bad_arguments():
    tr = tracer_of(trimesh.creation.box((1, 1, 1)))
    with pytest.raises(InputError, match="radius"):
        tr.ambient_occlusion(np.zeros((1, 3)), np.array([[0, 1, 0.0]]), radius=0, rays=4)
    with pytest.raises(InputError, match="rays"):
        tr.ambient_occlusion(np.zeros((1, 3)), np.array([[0, 1, 0.0]]), radius=1, rays=0)


def test_1024_stratified_rays_are_less_noisy_than_4096_plain_monte_carlo():
    """Why validation GT at 1024 rays counts as converged: this sampler's error at 1024 rays
    (against a 16,384-ray reference) is below the expected error of plain Monte Carlo at
    4096 rays, sqrt(mean a(1-a)/4096). Measured on real interiors too (docs/dataset_real.md)."""
    from deepao.engine.procedural import SceneSpec, generate
    from deepao.training.cameras import camera_path
    sc = generate(SceneSpec("room", 5, 1.0))
    tr = AOTracer(sc)
    d = sc.diagonal
    cam = camera_path(tr, np.random.default_rng(0), "room", 1, 32, 60.0, 1e-4 * d, 4 * d)[0]
    r = 0.1 * d
    ref = tr.render(cam, r, 16384, seed=0)[1]
    ao = tr.render(cam, r, 1024, seed=1)[1]
    rmse = float(np.sqrt(np.mean((ao - ref) ** 2)))
    plain_mc_4096 = float(np.sqrt(np.mean(ref * (1 - ref) / 4096)))
    assert plain_mc_4096 > 0.001 and rmse < 0.6 * plain_mc_4096


def test_visible_only_drops_what_no_pixel_shows():
    """A floor seen from above, with a roof above the camera: the roof shades the floor, but
    the view does not show it, so AO against only the visible triangles is open. With the
    GT's seed it is never darker than the full AO, pixel by pixel."""
    floor = trimesh.creation.box((20, 0.1, 20))
    floor.apply_translation((0, -0.05, 0))
    roof = trimesh.creation.box((20, 0.1, 20))
    roof.apply_translation((0, 3.0, 0))
    post = trimesh.creation.box((0.5, 1.0, 0.5))
    post.apply_translation((0, 0.5, 0))
    tr = tracer_of(floor, roof, post)
    cam = Camera(eye=(0, 2.5, 0.01), target=(0, 0, 0), width=32, height=32, near=0.05,
                 far=100, fov_y=60)
    hits, full = tr.render(cam, 4.0, 256, seed=3)
    seen = tr.visible_only(cam)
    assert seen.centre is tr.centre or np.array_equal(seen.centre, tr.centre)
    ao = np.ones_like(full)
    ao[hits.mask] = seen.ambient_occlusion(hits.position[hits.mask], hits.normal[hits.mask],
                                           4.0, 256, seed=3)
    assert np.all(ao >= full)
    world = hits.position + tr.centre
    floor_px = hits.mask & (world[..., 1] < 0.01)
    assert full[floor_px].mean() < 0.7                  # the roof shades the floor
    assert ao[floor_px].mean() > full[floor_px].mean() + 0.2    # not once it is gone
    assert ao[floor_px].min() < 0.97 < np.median(ao[floor_px])  # the post (shown) shades its foot
    # the visible set: floor and post, not the roof (12 triangles a box)
    n_floor = len(floor.faces)
    vis = tr.visible_triangles(cam)
    assert vis.min() < n_floor and not np.any((vis >= n_floor) & (vis < 2 * n_floor))
    with pytest.raises(InputError, match="supersample"):
        tr.visible_triangles(cam, 0)


def test_depth_buffer_triangles_join_neighbours_and_break_at_jumps():
    """Two triangles a 2×2 block of pixels; none across a depth jump above the ratio or
    touching a pixel without depth."""
    from deepao.engine.raytrace import depth_buffer_triangles
    flat = np.ones((3, 4), np.float32)
    assert len(depth_buffer_triangles(flat)) == 2 * 2 * 3
    step = flat.copy()
    step[:, 2:] = 1.5                                   # a 50 % jump between columns 1 and 2
    tri = depth_buffer_triangles(step)
    assert len(tri) == 2 * 2 * 2                        # the blocks across it are gone
    cols = tri % 4
    assert not np.any((cols.min(axis=1) <= 1) & (cols.max(axis=1) >= 2))
    assert len(depth_buffer_triangles(step, break_ratio=1.6)) == 12
    hole = flat.copy()
    hole[0, 0] = 0.0
    assert len(depth_buffer_triangles(hole)) == 12 - 2 and 0 not in depth_buffer_triangles(hole)
    with pytest.raises(InputError, match="break_ratio"):
        depth_buffer_triangles(flat, 0.9)
    with pytest.raises(InputError, match="H×W"):
        depth_buffer_triangles(flat[0])


def test_depth_buffer_only_traces_the_surface_the_buffer_holds():
    """A tilted floor alone reads open against its own depth buffer (the pixel mesh does not
    shade itself); with a post on it the post's foot is shaded as in the full AO, and the
    roof above the camera, which the buffer does not hold, shades nothing."""
    floor = trimesh.creation.box((20, 0.1, 20))
    floor.apply_translation((0, -0.05, 0))
    cam = Camera(eye=(0, 2.5, 1.5), target=(0, 0, 0), width=32, height=32, near=0.05,
                 far=100, fov_y=60)
    tr = tracer_of(floor)
    hits = tr.primary(cam)
    m = hits.mask
    alone = tr.depth_buffer_only(hits).ambient_occlusion(hits.position[m], hits.normal[m],
                                                         4.0, 64, seed=1)
    assert alone.min() > 0.99
    roof = trimesh.creation.box((20, 0.1, 20))
    roof.apply_translation((0, 3.0, 0))
    post = trimesh.creation.box((0.5, 1.0, 0.5))
    post.apply_translation((0, 0.5, 0))
    tr = tracer_of(floor, roof, post)
    hits, full = tr.render(cam, 4.0, 256, seed=3)
    m = hits.mask
    ao = np.ones_like(full)
    ao[m] = tr.depth_buffer_only(hits).ambient_occlusion(hits.position[m], hits.normal[m],
                                                         4.0, 256, seed=3)
    world = hits.position + tr.centre
    floor_px = m & (world[..., 1] < 0.01)
    assert full[floor_px].mean() < 0.7                  # the roof shades the floor
    assert ao[floor_px].mean() > full[floor_px].mean() + 0.2    # not in the buffer
    assert ao[floor_px].min() < 0.97 < np.median(ao[floor_px])  # the post shades its foot


def test_supersampled_visibility_finds_triangles_smaller_than_a_pixel():
    floor = trimesh.creation.box((20, 0.1, 20))
    floor.apply_translation((0, -0.05, 0))
    speck = trimesh.creation.box((0.02, 0.02, 0.02))     # ~1/6 of a pixel across
    speck.apply_translation((0.07, 0.01, 0.07))
    tr = tracer_of(floor, speck)
    cam = Camera(eye=(0, 5, 0.001), target=(0, 0, 0), width=32, height=32, near=0.05,
                 far=100, fov_y=60)
    n_floor = len(floor.faces)
    found = [bool(np.any(tr.visible_triangles(cam, s) >= n_floor)) for s in (1, 8)]
    assert found == [False, True]
