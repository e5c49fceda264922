"""A killed writer leaves the old file or the new one, never a half-written one: a subprocess
rewrites a file in a loop (alternating two versions) and is SIGKILLed at a random moment."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

WRITERS = {
    # export: the .deepao model file
    "deepao": ("""
        from deepao.engine import format as fmt
        from deepao.model_export.freeze import freeze
        from deepao.training.model import DeepAO, UNetConfig
        import torch
        models = []
        for seed in (0, 1):
            torch.manual_seed(seed)
            models.append(freeze(DeepAO(UNetConfig(widths=(8, 16, 32, 64))).eval()))
        def write(k): fmt.save(PATH, models[k])
        """, "model.deepao"),
    # training: model / checkpoint files
    "torch": ("""
        from deepao.training.model import DeepAO, UNetConfig, save_model
        import torch
        models = []
        for seed in (0, 1):
            torch.manual_seed(seed)
            models.append(DeepAO(UNetConfig(widths=(8, 16, 32, 64))))
        def write(k): save_model(PATH, models[k])
        """, "model.pt"),
    # dataset: EXR pairs
    "exr": ("""
        import numpy as np
        from deepao.engine import exr
        imgs = [np.full((512, 512), v, np.float32) for v in (0.25, 0.75)]
        def write(k): exr.write_ao(PATH, imgs[k])
        """, "ao.exr"),
}


def _check(kind, path):
    if kind == "deepao":
        from deepao.engine import format as fmt
        fmt.load(path)
    elif kind == "torch":
        from deepao.training.model import load_model
        load_model(path)
    else:
        from deepao.engine import exr
        a = exr.read_ao(path)
        assert np.all(a == a.flat[0]) and a.flat[0] in (0.25, 0.75)


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_killed_writer_leaves_a_whole_file(kind, tmp_path):
    setup, name = WRITERS[kind]
    path = tmp_path / name
    script = textwrap.dedent(setup).replace("PATH", repr(str(path))) + textwrap.dedent("""
        write(0)
        print("ready", flush=True)
        k = 1
        while True:
            write(k)
            k ^= 1
        """)
    rng = np.random.default_rng(0)
    for trial in range(3):
        p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
        assert p.stdout.readline().strip() == "ready"
        time.sleep(float(rng.uniform(0.05, 0.4)))
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        _check(kind, path)                  # the old or the new version, whole
    leftovers = sorted(f.name for f in tmp_path.iterdir() if f.name != name)
    # a kill can leave the temporary file behind, never a damaged target
    assert all(".tmp" in f for f in leftovers), leftovers
