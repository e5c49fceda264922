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
    with pytest.raises(InputError, match=r"normal.exr: normal EXR needs channels R,G,B.*it has "
                                         r"G, R.*--normal-channels"):
        exr.read_normal(tmp_path / "normal.exr")


@pytest.mark.parametrize("name", ["Y", "R", "depth", "V", "whatever.Z"])
def test_any_single_channel_file_is_depth_or_ao(tmp_path, rng, name):
    a = rng.random((3, 5)).astype(np.float32)
    exr.write_exr(tmp_path / "one.exr", {name: a})
    assert np.array_equal(exr.read_depth(tmp_path / "one.exr"), a)
    assert np.array_equal(exr.read_ao(tmp_path / "one.exr"), a)


@pytest.mark.parametrize("names", [("R", "G", "B"), ("X", "Y", "Z"), ("N.x", "N.y", "N.z"),
                                   ("N.R", "N.G", "N.B")])
def test_normals_from_the_usual_channel_triples(tmp_path, rng, names):
    n = rng.normal(size=(3, 5, 3)).astype(np.float32)
    chans = {c: n[..., i] for i, c in enumerate(names)}
    chans["A"] = np.ones((3, 5))                 # an unrelated channel beside them
    exr.write_exr(tmp_path / "n.exr", chans)
    assert np.array_equal(exr.read_normal(tmp_path / "n.exr"), n)


def test_ambiguous_files_list_their_channels_and_how_to_pick(tmp_path, rng):
    a, b = rng.random((2, 3, 4)).astype(np.float32)
    exr.write_exr(tmp_path / "d.exr", {"R": a, "G": b})
    with pytest.raises(InputError, match=r"d.exr: which channel is the depth\? It has G, R; "
                                         r"pick one with --depth-channel NAME"):
        exr.read_depth(tmp_path / "d.exr")
    assert np.array_equal(exr.read_depth(tmp_path / "d.exr", channel="G"), b)
    with pytest.raises(InputError, match=r"no channel 'Q' \(--depth-channel\); it has G, R"):
        exr.read_depth(tmp_path / "d.exr", channel="Q")
    three = {c: a for c in ("R", "G", "B", "X", "Y", "Z")}
    exr.write_exr(tmp_path / "n.exr", three)
    with pytest.raises(InputError, match=r"several channel triples.*R,G,B; X,Y,Z.*"
                                         r"--normal-channels A,B,C"):
        exr.read_normal(tmp_path / "n.exr")
    assert exr.read_normal(tmp_path / "n.exr", channels="X,Y,Z").shape == (3, 4, 3)
    # a file with the writer's own name keeps reading exactly as before
    exr.write_exr(tmp_path / "z.exr", {"Z": a, "A": b})
    assert np.array_equal(exr.read_depth(tmp_path / "z.exr"), a)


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
