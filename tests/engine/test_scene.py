import numpy as np
import pytest
import trimesh

from deepao.engine.errors import InputError
from deepao.engine.scene import load_scene
from deepao.engine import procedural


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "off", "glb", "gltf"])
def test_formats_load_same_triangles(tmp_path, ext):
    box = trimesh.creation.box((1, 2, 3))
    box.apply_translation((5, 0, 0))
    p = tmp_path / f"box.{ext}"
    box.export(p)
    s = load_scene(p)
    assert s.n_triangles == 12
    np.testing.assert_allclose(s.bounds(), [[4.5, -1, -1.5], [5.5, 1, 1.5]], atol=1e-6)


def test_scene_graph_transforms_are_applied(tmp_path):
    sc = trimesh.Scene()
    T = trimesh.transformations.translation_matrix((0, 10, 0))
    sc.add_geometry(trimesh.creation.box((1, 1, 1)), transform=T)
    sc.export(tmp_path / "s.glb")
    s = load_scene(tmp_path / "s.glb")
    np.testing.assert_allclose(s.bounds()[:, 1], [9.5, 10.5], atol=1e-6)


def test_authored_normals_kept(assets):
    s = load_scene(assets / "fireplace_room" / "fireplace_room.obj")
    assert all(m.normals is not None for m in s.meshes)
    s = load_scene(assets / "cornell_box" / "CornellBox-Original.obj")
    assert all(m.normals is None for m in s.meshes)


def test_bad_scene_files(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_scene(tmp_path / "nope.obj")
    (tmp_path / "x.fbx").write_text("x")
    with pytest.raises(InputError, match="unsupported scene format '.fbx'"):
        load_scene(tmp_path / "x.fbx")
    (tmp_path / "empty.obj").write_text("# nothing\n")
    with pytest.raises(InputError, match="empty.obj"):
        load_scene(tmp_path / "empty.obj")


@pytest.mark.parametrize("kind", procedural.KINDS)
def test_procedural_is_deterministic(kind):
    a = procedural.generate(procedural.SceneSpec(kind, 5, scale=2.0))
    b = procedural.generate(procedural.SceneSpec(kind, 5, scale=2.0))
    c = procedural.generate(procedural.SceneSpec(kind, 6, scale=2.0))
    assert np.array_equal(a.triangles(), b.triangles())
    assert a.triangles().shape != c.triangles().shape or not np.array_equal(
        a.triangles(), c.triangles())
    assert a.info["kind"] == kind and a.info["seed"] == 5 and a.info["scale"] == 2.0
