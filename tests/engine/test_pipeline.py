import json

import pytest

from deepao.engine.errors import InputError
from deepao.engine.pipeline import Pipeline, load_scene_file

CASES = [
    ({}, 1),                                                              # G-buffer only
    ({"composite": {}}, 2),                                               # no AO pass at all
    ({"ao": {"method": "gtao", "radius": 0.5}, "composite": {}}, 4),      # AO + denoise
    ({"ao": {"method": "gtao", "radius": 0.5, "denoise": False}}, 2),
    ({"ao": {"method": "hbao", "radius": 0.5}, "blur": {}, "debug": ["ao", "depth"]}, 3),
    # G-buffer + the shipped net's passes + composite
    ({"ao": {"method": "deepao", "radius": 0.5}, "composite": {"multibounce": True}}, "2+net"),
]


@pytest.mark.parametrize("effects,passes", CASES)
def test_passes_match_the_scene_file(egl_ctx, tmp_path, effects, passes):
    from deepao.engine.inference.model_file import SHIPPED_FROZEN
    if effects.get("ao", {}).get("method") == "deepao" and not SHIPPED_FROZEN.is_file():
        pytest.fail("the shipped model is missing")
    f = tmp_path / "scene.json"
    f.write_text(json.dumps({"scene": "builtin:room", "effects": effects}))
    p = Pipeline(egl_ctx, load_scene_file(f), size=32)
    out = p.frame()
    if passes == "2+net":
        from deepao.engine.inference.runtime import NeuralAO
        from deepao.engine.inference.model_file import load_frozen
        net = NeuralAO(egl_ctx, load_frozen(None))
        passes = 2 + net.n_passes
        # a prior model runs its classical passes too (the method's, + a denoise for some)
        passes += sum(p.classical for p in net.passes)
        net.release()
        assert passes >= 2 + 2 * 4     # at least 2 per U-Net level
    assert p.passes_last_frame == passes
    assert ("ao" in out) == ("ao" in effects) and ("shaded" in out) == ("composite" in effects)


@pytest.mark.parametrize("doc,msg", [
    ({"effects": {"bloom": {}}}, "unknown effect.*bloom"),
    ({"effects": {"blur": {}}}, "no 'ao' effect"),
    ({"effects": {"debug": ["albedo"]}}, "unknown debug view"),
    ({"scene": "x", "lights": []}, "unknown key"),
    ([1, 2], "mapping"),
])
def test_malformed_scene_files(tmp_path, doc, msg):
    f = tmp_path / "s.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=msg):
        load_scene_file(f)
