"""The pytest plugin hosts use (deepao.testing): registered by the package, its context
fixture, and assert_ao_matches with its diff image."""

import numpy as np
import pytest

from deepao.engine import exr
from deepao.engine.ao_pass import AmbientOcclusion
from deepao.testing import assert_ao_matches


def test_plugin_is_registered(pytestconfig):
    assert pytestconfig.pluginmanager.has_plugin("deepao")


def test_a_hosts_three_line_test(deepao_ctx, view, tmp_path):
    cam, gb = view
    golden = tmp_path / "ao.exr"
    exr.write_ao(golden, AmbientOcclusion(deepao_ctx, "gtao", radius=0.5).render_arrays(
        gb.depth, gb.normal, cam))
    # the host's test:
    ao = AmbientOcclusion(deepao_ctx, "gtao", radius=0.5).render_arrays(gb.depth, gb.normal, cam)
    m = assert_ao_matches(ao, golden, min_ssim=0.999, max_abs=1e-5)
    assert m["ssim"] > 0.999 and m["max_abs"] <= 1e-5


def test_a_mismatch_names_its_diff_image(tmp_path):
    want = np.full((24, 32), 0.8, np.float32)
    golden = tmp_path / "golden.exr"
    exr.write_ao(golden, want)
    got = want.copy()
    got[5, 7] = 0.2
    with pytest.raises(AssertionError, match=r"max \|diff\| 0\.6 \(max 0\.05\) at row 5, "
                                             r"column 7; diff image: .*golden\.diff\.png"):
        assert_ao_matches(got, golden)
    assert (tmp_path / "golden.diff.png").is_file()
    with pytest.raises(AssertionError, match="32x24"):
        assert_ao_matches(np.ones((3, 3)), golden)
    assert_ao_matches(want + 0.01, golden)          # within tolerance: passes
