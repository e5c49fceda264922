import numpy as np
import pytest

from deepao.engine import exr
from deepao.engine.errors import InputError


def test_round_trip_bit_exact(tmp_path, rng):
    d = rng.random((7, 11)).astype(np.float32)
    n = rng.normal(size=(7, 11, 3)).astype(np.float32)
    exr.write_depth(tmp_path / "depth.exr", d)
    exr.write_normal(tmp_path / "normal.exr", n)
    exr.write_ao(tmp_path / "ao.exr", d[::-1, ::2])  # strided view must be written correctly
    dd, nn = exr.read_gbuffer(tmp_path)
    assert np.array_equal(dd, d) and np.array_equal(nn, n)
    assert np.array_equal(exr.read_ao(tmp_path / "ao.exr"), d[::-1, ::2])


def test_missing_channel_names_file(tmp_path):
    exr.write_exr(tmp_path / "normal.exr", {"R": np.zeros((2, 2)), "G": np.zeros((2, 2))})
    with pytest.raises(InputError, match=r"normal.exr.*missing B"):
        exr.read_normal(tmp_path / "normal.exr")


def test_wrong_size(tmp_path):
    exr.write_depth(tmp_path / "depth.exr", np.ones((4, 4)))
    exr.write_normal(tmp_path / "normal.exr", np.ones((4, 5, 3)))
    with pytest.raises(InputError, match=r"normal.exr: expected 4x4.*got 5x4"):
        exr.read_gbuffer(tmp_path)


def test_nan_is_reported_with_location(tmp_path):
    d = np.ones((3, 3), np.float32)
    d[1, 2] = np.nan
    exr.write_depth(tmp_path / "depth.exr", d)
    with pytest.raises(InputError, match=r"depth.exr: 1 non-finite.*row 1, column 2"):
        exr.read_depth(tmp_path / "depth.exr")
    assert np.isnan(exr.read_depth(tmp_path / "depth.exr", allow_nan=True)[1, 2])


def test_not_an_exr(tmp_path):
    (tmp_path / "depth.exr").write_bytes(b"garbage" * 10)
    with pytest.raises(InputError, match="not a readable EXR"):
        exr.read_depth(tmp_path / "depth.exr")
    with pytest.raises(InputError, match="no such EXR"):
        exr.read_depth(tmp_path / "missing.exr")


def test_atomic_write_leaves_old_file_on_failure(tmp_path, monkeypatch):
    exr.write_depth(tmp_path / "depth.exr", np.ones((2, 2)))
    import OpenEXR

    class Boom:
        def __init__(self, *a):
            pass

        def write(self, path):
            open(path, "wb").write(b"half")
            raise KeyboardInterrupt

    monkeypatch.setattr(OpenEXR, "File", Boom)
    with pytest.raises(KeyboardInterrupt):
        exr.write_depth(tmp_path / "depth.exr", np.zeros((2, 2)))
    monkeypatch.undo()
    assert np.array_equal(exr.read_depth(tmp_path / "depth.exr"), np.ones((2, 2)))
    assert [p.name for p in tmp_path.iterdir()] == ["depth.exr"]
