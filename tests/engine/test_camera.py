import json

import numpy as np
import pytest

from deepao.engine.camera import Camera
from deepao.engine.errors import InputError

CAM = {"eye": [1, 2, 3], "target": [0, 0, 0], "up": [0, 1, 0], "fov_y": 50, "width": 64,
       "height": 32, "near": 0.05, "far": 1000}


def test_round_trip(tmp_path):
    p = tmp_path / "cam.json"
    p.write_text(json.dumps(CAM))
    cam = Camera.load(p)
    assert cam.width == 64 and cam.height == 32 and cam.eye == (1.0, 2.0, 3.0)
    cam.save(tmp_path / "b.json")
    assert Camera.load(tmp_path / "b.json") == cam


def test_view_rays_project_to_pixel_centres():
    cam = Camera.from_dict(CAM)
    rays = cam.view_rays()
    clip = np.concatenate([rays, np.ones(rays.shape[:2] + (1,))], -1) @ cam.projection_matrix().T
    ndc = clip[..., :2] / clip[..., 3:]
    j = (ndc[..., 0] + 1) / 2 * cam.width - 0.5
    i = (1 - ndc[..., 1]) / 2 * cam.height - 0.5
    ii, jj = np.mgrid[:cam.height, :cam.width]
    np.testing.assert_allclose(i, ii, atol=1e-9)
    np.testing.assert_allclose(j, jj, atol=1e-9)


def test_view_matrix_looks_down_minus_z():
    cam = Camera.from_dict(CAM)
    t = cam.view_matrix() @ np.array([0, 0, 0, 1.0])
    assert t[2] < 0 and abs(t[0]) < 1e-12 and abs(t[1]) < 1e-12


@pytest.mark.parametrize("text,msg", [
    ("{not json", "not valid JSON"),
    ("[1, 2]", "expected a JSON object"),
    (json.dumps({"target": [0, 0, 0]}), "missing required field.*eye"),
    (json.dumps({**CAM, "fov": 50}), "unknown camera field.*fov"),
    (json.dumps({**CAM, "eye": [1, 2]}), "'eye' must be 3"),
    (json.dumps({**CAM, "eye": [0, 0, 0]}), "same point"),
    (json.dumps({**CAM, "width": 0}), "'width' must be in 1..16384"),
    (json.dumps({**CAM, "width": 12.5}), "'width' must be a whole number"),
    (json.dumps({**CAM, "near": 10, "far": 1}), "0 < near < far"),
    (json.dumps({**CAM, "fov_y": 180}), "fov_y"),
    (json.dumps({**CAM, "up": [-1, -2, -3]}), "parallel"),
])
def test_malformed_camera_files(tmp_path, text, msg):
    p = tmp_path / "bad.json"
    p.write_text(text)
    with pytest.raises(InputError, match=msg) as e:
        Camera.load(p)
    assert str(p) in str(e.value)


def test_missing_camera_file(tmp_path):
    with pytest.raises(InputError, match="cannot read camera file"):
        Camera.load(tmp_path / "nope.json")
