"""A real GL 3.3 core context (Mesa capped with MESA_GL_VERSION_OVERRIDE, in a subprocess):
compute requested → a clear error; ``auto`` → the fragment path, matching PyTorch; every
classical method still runs (with texture fetches: image loads need 4.2, and asking for them
is a clear error)."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    import torch
    from deepao.engine.ao_pass import METHODS, AmbientOcclusion
    from deepao.engine.camera import Camera
    from deepao.engine.context import create_context
    from deepao.engine.errors import InputError
    from deepao.engine.inference.runtime import NeuralAO
    from deepao.model_export.freeze import freeze
    from deepao.training.model import DeepAO, UNetConfig

    ctx = create_context(sys.argv[1], require=330)
    out = {"version_code": ctx.version_code, "renderer": ctx.info["GL_RENDERER"]}
    try:
        NeuralAO(ctx, freeze(DeepAO(UNetConfig()).eval()), "compute")
        out["compute_error"] = None
    except InputError as exc:
        out["compute_error"] = str(exc)
    torch.manual_seed(0)
    m = DeepAO(UNetConfig(output="sigmoid")).eval()
    rng = np.random.default_rng(0)
    d = rng.uniform(1, 3, (13, 17)).astype(np.float32)
    n = rng.normal(size=(13, 17, 3)).astype(np.float32)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    cam = Camera(eye=(0, 0, 0), target=(0, 0, -1), width=17, height=13)
    ao = AmbientOcclusion(ctx, "deepao", radius=0.5, model=freeze(m))   # backend "auto"
    got = ao.render_arrays(d, n, cam)
    out["auto_backend"] = ao._neural.backend
    ao.release()
    with torch.no_grad():
        want = m(torch.from_numpy(d)[None, None], torch.from_numpy(n.transpose(2, 0, 1).copy())[None],
                 torch.tensor([0.5]))[0, 0].numpy()
    out["auto_max_err"] = float(np.abs(got - want).max())
    out["methods"] = {}
    for method in METHODS:
        if method == "deepao":
            continue
        a = AmbientOcclusion(ctx, method, radius=0.5)
        r = a.render_arrays(d, n, cam)
        a.release()
        out["methods"][method] = bool(np.isfinite(r).all() and r.min() >= 0 and r.max() <= 1)
    try:
        AmbientOcclusion(ctx, "gtao", radius=0.5, reads="image")
        out["image_error"] = None
    except InputError as exc:
        out["image_error"] = str(exc)
    out["gl_error"] = ctx.error
    print("RESULT " + json.dumps(out))
""")


@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_real_gl33_context_falls_back_to_fragment(backend, tmp_path):
    env = dict(os.environ, MESA_GL_VERSION_OVERRIDE="3.3", MESA_GLSL_VERSION_OVERRIDE="330",
               DEEPAO_GL=backend)
    p = subprocess.run([sys.executable, "-c", SCRIPT, backend], env=env, capture_output=True,
                       text=True, timeout=300, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    r = json.loads(line[len("RESULT "):])
    assert r["version_code"] == 330, r            # a real 3.3 context, not a fake object
    assert r["compute_error"] and "needs OpenGL >= 4.3" in r["compute_error"] \
        and "3.3" in r["compute_error"] and "fragment" in r["compute_error"], r
    assert r["auto_backend"] == "fragment", r
    assert r["auto_max_err"] <= 1e-4, r
    assert all(r["methods"].values()), r
    assert r["image_error"] and "needs OpenGL >= 4.2" in r["image_error"] \
        and "3.3" in r["image_error"], r
    assert r["gl_error"] == "GL_NO_ERROR", r
