"""The package as users get it: a wheel built from this tree, installed without extras into a
fresh virtual environment (no torch, trimesh, OpenEXR, scipy, ...), runs the shipped model and
every classical method. An editable install would hide a missing subpackage or data file."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

RUN = textwrap.dedent("""
    import importlib.util, sys
    import numpy as np
    import deepao
    from deepao.engine.ao_pass import METHODS, AmbientOcclusion
    from deepao.engine.camera import Camera
    from deepao.engine.context import create_context
    assert "site-packages" in deepao.__file__, deepao.__file__
    import glm                                   # a runtime dependency: hosts hold mat4s
    for absent in ("torch", "trimesh", "embreex", "OpenEXR", "scipy", "PIL", "tqdm"):
        assert importlib.util.find_spec(absent) is None, absent + " is installed"
    ctx = create_context()
    d = np.full((40, 48), 3.0, np.float32)
    d[:, 30:] = 2.0
    n = np.zeros((40, 48, 3), np.float32)
    n[..., 2] = 1
    cam = Camera(eye=(0, 0, 3), target=(0, 0, 0), fov_y=60, width=48, height=40, near=0.1,
                 far=100)
    for m in METHODS:
        ao = AmbientOcclusion(ctx, m, radius=0.5).render_arrays(d, n, cam)
        assert ao.shape == (40, 48) and np.isfinite(ao).all() and (ao <= 1).all(), m
        print(m, round(float(ao.min()), 4))
    ao = AmbientOcclusion(ctx, "deepao", radius=0.5, preset="high").render_arrays(d, n, cam)
    assert ao.shape == (40, 48) and np.isfinite(ao).all() and (ao <= 1).all(), "deepao high"
    print("ok")
    """)


@pytest.mark.slow
def test_wheel_without_extras_runs_every_method(tmp_path):
    wheels = tmp_path / "wheels"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                        "--no-build-isolation", "-w", str(wheels), str(ROOT)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    whl = next(wheels.glob("deepao_gl-*.whl"))
    # what users run is in it (the shipped models, the paper's network among the variants);
    # the trials' resumable runs are not (training/runs stays in the repository)
    import zipfile
    names = zipfile.ZipFile(whl).namelist()
    for model in ("default", "high", "variants/real_paper"):
        assert f"deepao/training/models/{model}/model.pt" in names, model
    assert not [x for x in names if x.startswith("deepao/training/runs/")]
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check",
                        str(whl)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    r = subprocess.run([str(py), "-c", RUN], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stdout + r.stderr[-3000:]
    assert all(m in r.stdout for m in ("deepao", "gtao", "hbao", "ssao", "crytek"))
    # a command that needs the tools extra says which one, in one line
    r = subprocess.run([str(venv / "bin" / "deepao"), "gt", "x.obj", "--camera", "c.json",
                        "--radius", "1", "--out", "o"], capture_output=True, text=True,
                       cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "pip install 'deepao-gl[tools]'" in r.stderr
    # and one that needs torch (the train extra), the same way
    r = subprocess.run([str(venv / "bin" / "deepao"), "train", "--data", "d", "--out", "o"],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "pip install 'deepao-gl[train]'" in r.stderr
