"""The numbered samples run headless (small sizes)."""

import subprocess
import sys
from pathlib import Path

import pytest

SAMPLES = Path(__file__).resolve().parents[2] / "samples"


def run(script, *args, cwd):
    r = subprocess.run([sys.executable, str(SAMPLES / script), *args], cwd=cwd,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout


@pytest.mark.parametrize("method", ["gtao", "deepao"])
def test_02_moderngl_host(tmp_path, method):
    from deepao.engine.inference.model_file import SHIPPED_FROZEN
    if method == "deepao" and not SHIPPED_FROZEN.is_file():
        pytest.fail("the shipped model is missing")
    out = run("02_moderngl_host.py", "--method", method, "--size", "48", "--out", "s.png",
              cwd=tmp_path)
    assert (tmp_path / "s.png").is_file() and method in out


def test_01_gbuffer_and_ao(tmp_path):
    run("01_gbuffer_and_ao.py", "--size", "48", "--rays", "16", "--out", "a.png", cwd=tmp_path)
    assert (tmp_path / "a.png").is_file()


def test_03_pyopengl_host(tmp_path):
    pytest.importorskip("pyrender")
    import OpenGL
    if tuple(int(x) for x in OpenGL.__version__.split(".")[:3]) < (3, 1, 10):
        pytest.skip(f"PyOpenGL {OpenGL.__version__} (pyrender's pin) lacks OSMesa context "
                    "attributes; install.sh installs 3.1.10 after it")
    out = run("03_pyopengl_host.py", "--size", "48", "--out", "p.png", cwd=tmp_path)
    from PIL import Image
    import numpy as np
    a = np.asarray(Image.open(tmp_path / "p.png"))
    assert "inside pyrender" in out and a.min() < 250 and a.max() == 255


def test_sponza_demo_fallback_atrium(tmp_path, monkeypatch):
    monkeypatch.setenv("DEEPAO_ASSETS", str(tmp_path / "no-assets"))
    out = run("sponza/sponza_demo.py", "--frames", "2", "--size", "32", "--rays", "8",
              "--out", "o", cwd=tmp_path)
    assert "procedural atrium" in out
    assert (tmp_path / "o" / "frame_01_demo.png").is_file()
    assert (tmp_path / "o" / "timing.md").read_text().count("| gtao |") == 2


def test_sponza_demo_on_sponza(tmp_path, assets):
    out = run("sponza/sponza_demo.py", str(assets / "sponza" / "sponza_mcguire.obj"),
              "--frames", "1", "--size", "48", "--rays", "8", "--out", "o", cwd=tmp_path)
    assert "sponza_mcguire" in out and (tmp_path / "o" / "frame_00_demo.png").is_file()


def test_demo_window_under_xvfb(tmp_path):
    import shutil
    import numpy as np
    from PIL import Image
    if shutil.which("xvfb-run") is None:
        pytest.fail("xvfb-run is needed (install.sh installs xvfb)")
    shot = tmp_path / "win.png"
    r = subprocess.run(["xvfb-run", "-a", sys.executable, "-m", "deepao", "demo", "--window",
                        "--size", "64", "--frames", "3", "--screenshot", str(shot)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    a = np.asarray(Image.open(shot))
    assert a.shape == (64, 64, 3) and a.std() > 5 and "3 frames" in r.stdout


def test_sponza_window_under_xvfb(tmp_path, monkeypatch):
    import shutil
    if shutil.which("xvfb-run") is None:
        pytest.fail("xvfb-run is needed (install.sh installs xvfb)")
    monkeypatch.setenv("DEEPAO_ASSETS", str(tmp_path / "none"))
    r = subprocess.run(["xvfb-run", "-a", sys.executable, str(SAMPLES / "sponza" /
                        "sponza_demo.py"), "--window", "--size", "48", "--frames-window", "2",
                        "--screenshot", str(tmp_path / "s.png")], capture_output=True,
                       text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "s.png").is_file() and "2 frames" in r.stdout


def _apply_patch(text: str, patch: str) -> str:
    """A unified diff applied to ``text`` (context checked), as ``patch`` would."""
    import re
    src, out, at = text.splitlines(), [], 0
    lines = patch.splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("@@"))
    while k < len(lines):
        start = int(re.match(r"@@ -(\d+)", lines[k]).group(1)) - 1
        out += src[at:start]
        at = start
        k += 1
        while k < len(lines) and not lines[k].startswith("@@"):
            tag, body = lines[k][:1], lines[k][1:]
            if tag in " -":
                assert src[at] == body, f"patch context differs at line {at + 1}"
                at += 1
            if tag in " +":
                out.append(body)
            k += 1
    return "\n".join(out + src[at:]) + "\n"


def test_moderngl_window_port_is_three_changed_lines(tmp_path):
    """samples/moderngl_window: the host renderer with its own SSAO, and deepao.patch that
    ports it in exactly three changed lines (import, creation, render); both run headless
    (EGL) and the AO differs."""
    import shutil
    import numpy as np
    from PIL import Image
    pytest.importorskip("moderngl_window")
    folder = tmp_path / "mw"
    shutil.copytree(SAMPLES / "moderngl_window", folder)
    patch = (folder / "deepao.patch").read_text()
    removed = [ln for ln in patch.splitlines() if ln.startswith("-") and not ln.startswith("---")]
    added = [ln for ln in patch.splitlines() if ln.startswith("+") and not ln.startswith("+++")]
    assert len(removed) == len(added) == 3, patch
    (folder / "deferred_deepao.py").write_text(
        _apply_patch((folder / "deferred_ssao.py").read_text(), patch))
    shots = {}
    for name in ("deferred_ssao.py", "deferred_deepao.py"):
        shot = tmp_path / f"{name}.png"
        r = subprocess.run([sys.executable, str(folder / name), "--window", "headless",
                            "--backend", "egl", "--frames", "2", "--screenshot", str(shot)],
                           cwd=folder, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        shots[name] = np.asarray(Image.open(shot)).astype(float)
        assert shots[name].shape == (240, 320, 3) and shots[name].std() > 5
    assert np.abs(shots["deferred_ssao.py"] - shots["deferred_deepao.py"]).mean() > 0.5
