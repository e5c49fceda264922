"""The import layers hold: import-linter's contracts (.importlinter) on the package as it is
installed, no import cycle between modules anywhere, and the shipped model runs through
``AmbientOcclusion`` with torch (and the training stage) blocked from import."""

import configparser
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _staged(tmp_path) -> Path:
    """The `deepao` namespace laid out as a wheel installs it (setup.cfg's package_dir)."""
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    mapping = {}
    for line in cfg["options"]["package_dir"].strip().splitlines():
        name, folder = (x.strip() for x in line.split("="))
        mapping[name] = folder
    out = tmp_path / "stage"
    for name, folder in sorted(mapping.items()):
        shutil.copytree(ROOT / folder, out / Path(*name.split(".")),
                        ignore=shutil.ignore_patterns("__pycache__", "c", "models"),
                        dirs_exist_ok=True)
    return out


def test_import_linter_contracts(tmp_path):
    stage = _staged(tmp_path)
    r = subprocess.run([sys.executable, "-c", "from importlinter.cli import lint_imports_command;"
                        " lint_imports_command()", "--config", str(ROOT / ".importlinter"),
                        "--no-cache"], cwd=stage, capture_output=True, text=True,
                       env={"PYTHONPATH": str(stage), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "broken" in r.stdout and "0 broken" in r.stdout


def test_app_contract_lists_every_application_module():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / ".importlinter")
    listed = set(cfg["importlinter:contract:app"]["forbidden_modules"].split())
    app = {f"deepao.{p.stem}" for p in (ROOT / "deepao").glob("*.py")
           if p.stem not in ("__init__", "__main__")}
    assert app == listed


def test_no_import_cycles(tmp_path):
    grimp = pytest.importorskip("grimp")
    stage = _staged(tmp_path)
    sys.path.insert(0, str(stage))
    saved = {k: v for k, v in sys.modules.items() if k == "deepao" or k.startswith("deepao.")}
    for k in saved:
        del sys.modules[k]
    try:
        graph = grimp.build_graph("deepao", cache_dir=None)
    finally:
        sys.path.remove(str(stage))
        for k in [k for k in sys.modules if k == "deepao" or k.startswith("deepao.")]:
            del sys.modules[k]
        sys.modules.update(saved)
    mods = sorted(graph.modules)
    # Tarjan's strongly connected components: a cycle is a component of more than one module
    index, low, stack, on, comps, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            comps.append(comp)

    sys.setrecursionlimit(10000)
    for m in mods:
        if m not in index:
            visit(m)
    # a package and its own submodules (``deepao.engine`` ↔ ``deepao.engine.x``) are one unit
    cycles = [c for c in comps if len({x for x in c if not any(
        y != x and y.startswith(x + ".") for y in c)}) > 1 and len(c) > 1]
    assert len(mods) > 50 and not cycles, cycles


def test_shipped_model_runs_with_torch_blocked():
    code = textwrap.dedent("""
        import importlib.abc, sys
        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path, target=None):
                if name.split(".")[0] == "torch" or name.startswith("deepao.training") \\
                        or name.startswith("deepao.model_export"):
                    raise ImportError("blocked " + name)
        sys.meta_path.insert(0, Block())
        import numpy as np
        from deepao.engine.ao_pass import AmbientOcclusion
        from deepao.engine.camera import Camera
        from deepao.engine.context import create_context
        ctx = create_context()
        d = np.full((40, 48), 3.0, np.float32)
        d[:, 30:] = 2.0
        n = np.zeros((40, 48, 3), np.float32); n[..., 2] = 1
        cam = Camera(eye=(0, 0, 3), target=(0, 0, 0), fov_y=60, width=48, height=40,
                     near=0.1, far=100)
        ao = AmbientOcclusion(ctx, "deepao", radius=0.5).render_arrays(d, n, cam)
        assert ao.shape == (40, 48) and np.isfinite(ao).all() and (ao < 1).any()
        assert not any(k == "torch" or k.startswith("torch.") for k in sys.modules)
        print("ok")
        """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-3000:]
