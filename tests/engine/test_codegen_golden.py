"""Generated GLSL is byte-identical to the recorded sources: every pass of the packs of a fixed
network (the shipped architecture with its GTAO prior and seeded weights, so shipping a new
model changes nothing here) in every configuration hashes to ``codegen_hashes.json``, and so do
the saved packs' ``pack.json`` and ``weights.bin``. A refactor of the planner or the generator
must keep these; a deliberate change of the generated code regenerates the file
(``python tests/engine/test_codegen_golden.py``) in the same commit, saying why."""

import hashlib
import itertools
import json
import sys
import tempfile
from pathlib import Path

from deepao.engine.inference.pack import build_pack, load_pack, save_pack


# the shipped architecture when this file was written (widths, up convs, GTAO-low prior)
ARCH = {"widths": [4, 8, 16, 32], "up_widths": [32, 16, 4, 2], "slope": 0.01, "batchnorm": True,
        "bn_eps": 1e-05, "depth_clamp": 32.0, "depth_scale": 0.25, "output": "clamp",
        "prior": {"method": "gtao", "preset": "low", "radius_scale": 1.275, "power": 1.15,
                  "bias": 0.02, "angle_bias": 0.1, "falloff": 0.3, "denoise": True,
                  "denoise_sharpness": 0.05}}


def fixed_model():
    import torch

    from deepao.model_export.freeze import freeze
    from deepao.training.model import DeepAO, UNetConfig
    cfg = UNetConfig.from_dict(ARCH)
    torch.manual_seed(1234)
    return freeze(DeepAO(cfg).eval())

GOLDEN = Path(__file__).with_name("codegen_hashes.json")
CONFIGS = [c for c in itertools.product(("compute", "fragment"), (True, False), (False, True),
                                        ("literal", "ubo"), ("image", "buffer"))
           if not (c[0] == "fragment" and c[4] == "buffer")]


def hashes() -> dict:
    """Per configuration: the hash of every pass's sources, and (key + " pack") the hashes of
    the saved pack's ``pack.json`` and ``weights.bin`` (what C hosts read)."""
    model = fixed_model()
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        # the direct conv kernel with texture reads under the configuration's own key (as
        # recorded before the variants), the kernel variants where they run (compute, literal
        # weights), and imageLoad reads (compute) with the direct and the lerp kernel, the
        # lerp kernel's also with the host depth and prior loaded as images (NeuralAO's)
        runs = [(c, "direct", "texture", False, "") for c in CONFIGS] + \
            [(c, k, "texture", False, f" {k}") for k in ("winograd", "lerp") for c in CONFIGS
             if c[0] == "compute" and c[3] == "literal"] + \
            [(c, k, "image", False, f" {k} reads=image") for k in ("direct", "lerp")
             for c in CONFIGS if c[0] == "compute" and (c[3] == "literal" or k == "direct")] + \
            [(c, "lerp", "image", True, " lerp reads=image host_images") for c in CONFIGS
             if c[0] == "compute" and c[3] == "literal"]
        for (target, fused, fp16, weights, store), kernel, reads, host, suffix in runs:
            pack = build_pack(model, target, fused, fp16, weights=weights, store=store,
                              kernel=kernel, reads=reads, host_images=host)
            key = f"{target} fused={fused} fp16={fp16} {weights} {store}{suffix}"
            out[key] = [hashlib.sha256(json.dumps(p.shaders, sort_keys=True).encode()).hexdigest()
                        for p in pack.passes]
            folder = Path(tmp, key.replace(" ", "_").replace("=", ""))
            save_pack(pack, folder)
            out[key + " pack"] = [hashlib.sha256((folder / name).read_bytes()).hexdigest()
                                  for name in ("pack.json", "weights.bin")]
    return out


def test_generated_sources_are_unchanged():
    want = json.loads(GOLDEN.read_text())
    got = hashes()
    assert set(got) == set(want)
    changed = [k for k in got if got[k] != want[k]]
    assert not changed, f"generated GLSL changed in: {changed}"


def test_a_loaded_pack_saves_the_same_files(tmp_path):
    """A pack read back from its folder is the same passes: saving it again writes the same
    pack.json and weights.bin (the load path rebuilds every pass field the file holds)."""
    model = fixed_model()
    for target, fused, fp16, weights, store in CONFIGS[::3]:
        a, b = tmp_path / "a", tmp_path / "b"
        save_pack(build_pack(model, target, fused, fp16, weights=weights, store=store), a)
        loaded = load_pack(a)
        doc = json.loads((a / "pack.json").read_text())
        assert [p.outputs for p in loaded.passes] == [d["outputs"] for d in doc["passes"]]
        assert [p.dispatch for p in loaded.passes] == [d["dispatch"] for d in doc["passes"]]
        save_pack(loaded, b)
        for name in ("pack.json", "weights.bin"):
            assert (a / name).read_bytes() == (b / name).read_bytes(), (target, fused, name)


if __name__ == "__main__":
    GOLDEN.write_text(json.dumps(hashes(), indent=1) + "\n")
    print(f"wrote {GOLDEN}", file=sys.stderr)
