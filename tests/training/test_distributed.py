"""Training where users train: device choice, data-parallel processes, safe checkpoints."""

import os
import subprocess
import sys

import pytest
import torch

from deepao.engine.errors import InputError
from deepao.training import dataset as ds
from deepao.training.distributed import resolve_device
from deepao.training.model import DeepAO, UNetConfig
from deepao.training.recipes import tiny
from deepao.training.train import TrainConfig, load_checkpoint, train

# 2 processes (gloo) against 1 with the same global batch: the same arithmetic up to the
# summation order of the all-reduces, so the weights agree to float32 rounding after a few
# Adam steps. Exception: a conv bias that feeds a BatchNorm has a true gradient of exactly 0
# (the norm subtracts it again); Adam scales its float noise up to full steps, so those
# biases are compared through what they do, the model's output (train and eval mode).
DDP_ATOL = 1e-5
# In eval mode the running mean carries the bias noise (momentum 0.1) without the bias
# cancelling it exactly.
EVAL_ATOL = 1e-3


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny_dist")
    ds.build(tiny(), out, quiet=True)
    return out


def test_device_choice():
    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(InputError, match="--device"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="no CUDA device"):
            resolve_device("cuda")


def _torchrun(n, data, run, cfg_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={n}",
         "-m", "deepao.cli", "train", "--data", str(data), "--out", str(run),
         "--config", str(cfg_path), "--device", "cpu"],
        capture_output=True, text=True, env=env, timeout=600)


def test_two_processes_train_like_one(tiny_data, tmp_path):
    import json
    from dataclasses import asdict

    cfg = TrainConfig(epochs=2, batch=4, crop=16, seed=5, threads=1,
                      model={"widths": [4, 8], "batchnorm": True})
    cfg_path = tmp_path / "cfg.json"
    cfg_path.write_text(json.dumps(asdict(cfg)))
    runs = {}
    for n in (1, 2):
        r = _torchrun(n, tiny_data, tmp_path / f"run{n}", cfg_path)
        assert r.returncode == 0, r.stderr[-3000:]
        runs[n] = load_checkpoint(tmp_path / f"run{n}" / "checkpoint.pt")
    a, b = runs[1]["model"], runs[2]["model"]
    assert runs[1]["steps"] == runs[2]["steps"] > 0
    cancelled = {f"{p}.{i}.{q}" for i in range(2) for p, q in (("up", "bias"),
                                                                ("bn", "running_mean"))}
    for k in a:
        if k in cancelled:
            continue
        if a[k].is_floating_point():
            torch.testing.assert_close(a[k], b[k], atol=DDP_ATOL, rtol=0, msg=k)
        else:
            assert torch.equal(a[k], b[k]), k
    m = {}
    for n, sd in ((1, a), (2, b)):
        m[n] = DeepAO(UNetConfig.from_dict(cfg.model))
        m[n].load_state_dict(sd)
    g = torch.Generator().manual_seed(0)
    d = torch.rand(2, 1, 24, 24, generator=g) + 1
    nrm = torch.nn.functional.normalize(torch.randn(2, 3, 24, 24, generator=g), dim=1)
    for train_mode, atol in ((True, 1e-5), (False, EVAL_ATOL)):
        for n in m:
            m[n].train(train_mode)
        with torch.no_grad():
            y1, y2 = m[1](d, nrm, torch.ones(2)), m[2](d, nrm, torch.ones(2))
        print(train_mode, float((y1 - y2).abs().max()))
        torch.testing.assert_close(y1, y2, atol=atol, rtol=0)
    # the weights moved: the comparison is not of two untouched initialisations
    torch.manual_seed(cfg.seed)
    init = DeepAO(UNetConfig.from_dict(cfg.model)).state_dict()
    assert max(float((a[k] - init[k]).abs().max()) for k in a if a[k].is_floating_point()) > 1e-3


def test_uneven_global_batch_is_refused(tiny_data, tmp_path):
    import json
    from dataclasses import asdict

    cfg = TrainConfig(epochs=1, batch=3, crop=16, seed=5, threads=1,
                      model={"widths": [4, 8]})
    cfg_path = tmp_path / "cfg.json"
    cfg_path.write_text(json.dumps(asdict(cfg)))
    r = _torchrun(2, tiny_data, tmp_path / "run", cfg_path)
    assert r.returncode != 0 and "multiple of --nproc_per_node" in r.stderr


def test_checkpoint_loads_weights_only_and_refuses_code(tiny_data, tmp_path):
    run = tmp_path / "run"
    train(tiny_data, run, TrainConfig(epochs=1, batch=4, crop=None, seed=1), progress=False,
          device="cpu")
    ck = load_checkpoint(run / "checkpoint.pt")        # plain tensors and values only
    assert ck["epoch"] == 1 and isinstance(ck["rng"]["state"]["state"], str)

    class Evil:
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    bad = tmp_path / "bad" / "checkpoint.pt"
    bad.parent.mkdir()
    torch.save({"model": Evil()}, bad)
    with pytest.raises(InputError, match="not a loadable checkpoint"):
        load_checkpoint(bad)
