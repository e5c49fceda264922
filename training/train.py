"""``deepao train``: train the U-Net on a built dataset, resumable and seeded.

A run folder holds ``config.json`` (network + training settings), ``checkpoint.pt`` (model,
optimiser, RNG states, epoch; written atomically each epoch), ``best.pt`` (the model with the
best validation SSIM), ``metrics.csv`` (one row per epoch) and ``curve.png`` (loss and SSIM).
Validation uses only the manifest's validation scenes.

``device``: ``auto`` (CUDA when present, else the CPU), ``cpu`` or ``cuda``. Started by
``torchrun --nproc_per_node N``, the processes train one model data-parallel
(:mod:`deepao.training.distributed`): the same global batch, each process its share, rank 0
writes the run folder. Checkpoints hold tensors and plain values only and load with
``weights_only=True``, so a checkpoint from elsewhere cannot run code; a run resumes on
another machine, device or process count from its folder.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from deepao.engine.ao_settings import check_turns
from deepao.engine.atomic import atomic_target, atomic_write_text
from deepao.engine.errors import InputError

from . import distributed
from .data import PairSet, turn, unturn
from .dataset import load_manifest
from .metrics import image_metrics, ssim_loss
from .model import (DeepAO, UNetConfig, deepened_state, load_model, save_model,
                    widened_state)


@dataclass
class TrainConfig:
    model: dict = field(default_factory=lambda: UNetConfig().to_dict())
    lr: float = 1e-4
    lr_schedule: str = "constant"      # or "cosine": lr → lr_min over `epochs`, set per epoch
    lr_min: float = 0.0
    batch: int = 16
    epochs: int = 30
    crop: int = 128
    crop_candidates: int = 1           # > 1: per-pair crops, the most occluded of this many
    l1_weight: float = 0.0
    l2_weight: float = 0.0             # × mean squared error (lowers RMSE; SSIM alone does not)
    # the training GT's per-pixel noise variance as gt_noise × AO(1 − AO): the SSIM loss takes
    # it out of the target's local variance (metrics.ssim_loss); 0: the target taken as exact
    gt_noise: float = 0.0
    # > 0: each step also runs the batch turned by one of the square's 7 other symmetries
    # (flips, quarter turns; data.turn) and takes the prediction back; the loss is both
    # predictions' mean loss + this × their mean squared difference, so the network learns
    # to give one answer whichever way a view is turned (training/configs/README.md:
    # "Turning consistency"). A step then costs two. 0: one prediction, as before
    consistency_weight: float = 0.0
    # 2: train and validate the network as it runs with AOSettings.turns = 2 (the mean of the
    # view's AO and its mirror's, DeepAO.forward(turns=2)), so the loss sees the averaged AO
    # the runtime shows. A step then costs two. 1: one prediction, as before
    turns: int = 1
    init: str | None = None            # start from this model file's weights (a fine-tune)
    # for mixed-FOV data: scale each pair's R by (f / this)^FOOTPRINT_EXPONENT in training and
    # validation, and record this as the model's training focal length (engine.footprint)
    footprint_ref_px: float | None = None
    seed: int = 0
    threads: int | None = None
    max_minutes: float | None = None   # stop (resumably) after this much training time
    val_limit: int | None = None       # validate on at most this many val pairs

    @classmethod
    def load(cls, path) -> "TrainConfig":
        p = Path(path)
        try:
            d = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"--config {p}: cannot read a JSON config ({exc})") from None
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise InputError(f"--config {p}: unknown field(s) {', '.join(sorted(unknown))}")
        return cls(**d).checked(p)

    def checked(self, where="config") -> "TrainConfig":
        if self.lr_schedule not in SCHEDULES:
            raise InputError(f"{where}: lr_schedule {self.lr_schedule!r} is not one of "
                             f"{', '.join(SCHEDULES)}")
        if not self.lr > 0 or not 0 <= self.lr_min <= self.lr:
            raise InputError(f"{where}: need lr > 0 and 0 <= lr_min <= lr "
                             f"(got lr {self.lr}, lr_min {self.lr_min})")
        if self.footprint_ref_px is not None and not self.footprint_ref_px > 0:
            raise InputError(f"{where}: footprint_ref_px must be > 0 or null, got "
                             f"{self.footprint_ref_px}")
        if self.l1_weight < 0 or self.l2_weight < 0:
            raise InputError(f"{where}: l1_weight and l2_weight must be >= 0 "
                             f"(got {self.l1_weight}, {self.l2_weight})")
        for key in ("gt_noise", "consistency_weight"):
            g = getattr(self, key)
            if isinstance(g, bool) or not (isinstance(g, (int, float)) and math.isfinite(g)
                                           and g >= 0):
                raise InputError(f"{where}: {key} must be a finite number >= 0, got {g!r}")
        check_turns(self.turns, f"{where}: turns")
        if self.turns == 2 and self.consistency_weight:
            raise InputError(f"{where}: turns 2 and consistency_weight > 0 cannot be combined "
                             "(choose one)")
        try:
            # every field explicit, a prior's calibrated settings included: the run's
            # config.json records what it trains (a later calibration cannot change a resume)
            self.model = UNetConfig.from_dict(dict(self.model)).to_dict()
        except (TypeError, ValueError) as exc:
            raise InputError(f"{where}: model: {exc}") from None
        return self

    def lr_at(self, epoch: int) -> float:
        """Learning rate for 0-based ``epoch``: constant, or cosine from ``lr`` at epoch 0 to
        ``lr_min`` at ``epochs`` (a function of the epoch and the config only, so a resumed run
        continues the same curve; resuming with a larger ``epochs`` stretches what is left)."""
        if self.lr_schedule == "constant":
            return self.lr
        t = min(epoch / max(1, self.epochs), 1.0)
        return self.lr_min + (self.lr - self.lr_min) * 0.5 * (1.0 + math.cos(math.pi * t))


SCHEDULES = ("constant", "cosine")


FIELDS = ["epoch", "steps", "train_loss", "val_ssim", "val_rmse", "val_mae", "val_psnr",
          "samples_per_s", "seconds"]


def _atomic_torch_save(obj, path: Path):
    with atomic_target(path) as tmp:
        torch.save(obj, tmp)


@torch.no_grad()
def validate(model: DeepAO, val: PairSet, batch: int = 8, device=None, turns: int = 1) -> dict:
    """Mean image metrics of ``model`` (run with ``turns``) over the pairs of ``val``."""
    model.eval()
    rows = []
    for s in range(0, len(val), batch):
        idx = np.arange(s, min(s + batch, len(val)))
        d, n, a, r, pr = val.batch(idx)
        if device is not None:
            d, n, r, pr = _to(device, d, n, r, pr)
        p = model(d, n, r, pr, turns=turns).cpu().numpy()
        for j, i in enumerate(idx):
            rows.append(image_metrics(p[j, 0], a.numpy()[j, 0]))
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}


def plot_curve(csv_path: Path, png_path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(open(csv_path)))
    if not rows:
        return
    ep = [int(r["epoch"]) for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    ax[0].plot(ep, [float(r["train_loss"]) for r in rows],
               label="train loss (1−SSIM + L1/L2 terms)")
    ax[0].set_xlabel("epoch"); ax[0].set_ylabel("loss"); ax[0].legend(); ax[0].grid(alpha=.3)
    ax[1].plot(ep, [float(r["val_ssim"]) for r in rows], label="val SSIM", color="C1")
    ax[1].set_xlabel("epoch"); ax[1].set_ylabel("SSIM"); ax[1].legend(); ax[1].grid(alpha=.3)
    r2 = ax[1].twinx()
    r2.plot(ep, [float(r["val_rmse"]) for r in rows], label="val RMSE", color="C2", ls="--")
    r2.set_ylabel("RMSE")
    fig.tight_layout()
    with atomic_target(png_path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _to(device, *tensors):
    return tuple(None if t is None else t.to(device) for t in tensors)


def _rng_state(rng: np.random.Generator) -> dict:
    """The generator's state with its 128-bit integers as strings (weights_only-safe)."""
    st = rng.bit_generator.state
    return {"bit_generator": st["bit_generator"],
            "state": {k: str(v) for k, v in st["state"].items()},
            "has_uint32": int(st["has_uint32"]), "uinteger": int(st["uinteger"])}


def _set_rng_state(rng: np.random.Generator, st: dict) -> None:
    st = dict(st)
    st["state"] = {k: int(v) for k, v in st["state"].items()}
    rng.bit_generator.state = st


def load_checkpoint(path: Path) -> dict:
    """A run's checkpoint, loaded with ``weights_only=True`` (no code runs)."""
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for damaged or unsafe files
        raise InputError(f"{path}: not a loadable checkpoint ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0]})") from None


def _init_weights(config: TrainConfig, train_set: PairSet | None = None) -> dict:
    """The state dict of ``config.init`` (a model file of the run's architecture), which the
    run starts from: a fine-tune. Its optimiser state starts fresh. A prior model may start
    from one with another prior spec (a prior swap: the same weights, another classical
    input), any model from a narrower one of the same levels (``widths`` / ``up_widths``
    at least the init's: :func:`~.model.widened_state`, the same function at the start), or
    from one with a level fewer (:func:`~.model.deepened_state`, nearly the same function;
    64 training crops of ``train_set`` set the new level's BatchNorm, and without
    ``train_set`` only the configs are checked); every other field of the model config must
    match."""
    src = load_model(config.init)
    cfg = UNetConfig.from_dict(config.model)
    want, have = cfg.to_dict(), src.cfg.to_dict()
    if ("prior" in have) != ("prior" in want):
        raise InputError(f"init {config.init}: its model config {have} differs from the run's "
                         f"{want}")
    if {k: v for k, v in have.items() if k != "prior"} == \
            {k: v for k, v in want.items() if k != "prior"}:
        return src.state_dict()
    if "prior" in have:     # a prior swap may come with the widening
        src.cfg.prior = cfg.prior
    try:
        if len(cfg.widths) == len(src.cfg.widths) + 1:
            return deepened_state(src, cfg, _calibration(src, cfg, config, train_set))
        return widened_state(src, cfg)
    except ValueError as exc:
        raise InputError(f"init {config.init}: its model config {have} differs from the run's "
                         f"{want} ({exc})") from None


def _calibration(src: DeepAO, cfg: UNetConfig, config: TrainConfig,
                 train_set: PairSet | None, n: int = 64) -> torch.Tensor:
    """``src``'s features of ``n`` training crops drawn as training draws them (from a
    generator of their own, so the run's draws stay as they were), or one blank tile of the
    run's (``cfg``'s) size multiple where there is no ``train_set`` (a check of the configs
    only)."""
    if train_set is None:
        return torch.zeros(1, src.down[0].in_channels, cfg.multiple, cfg.multiple)
    rng = np.random.default_rng(config.seed + 1)
    idx = np.sort(rng.choice(len(train_set), size=min(n, len(train_set)), replace=False))
    d, nrm, _, r, pr = train_set.batch(idx, rng, config.crop, config.crop_candidates)
    return src.features(d, nrm, r, pr)[0]


def train(data, run, config: TrainConfig | None = None, resume: bool = False,
          progress: bool = True, device: str = "auto") -> dict:
    from tqdm import tqdm

    dev = distributed.resolve_device(device)
    world = distributed.init_world(dev)
    progress = progress and world.main
    run = Path(run)
    data = Path(data)
    ckpt_path = run / "checkpoint.pt"
    # every process sees the folder as it was before rank 0 writes its config.json into it
    # (else a slower rank finds a fresh run "already there")
    had_run = run.exists() and (run / "config.json").is_file()
    # a bad --data fails here, before the run folder is written (else the folder would hold a
    # config.json and refuse the corrected command as "already holds a run")
    manifest = load_manifest(data)
    for split in ("train", "val"):
        if not any(p["split"] == split and p["rotation"] == 0 for p in manifest["pairs"]):
            raise InputError(f"--data {data}: its manifest.json lists no {split} pairs")
    distributed.barrier()
    if had_run:
        saved = TrainConfig(**json.loads((run / "config.json").read_text()))
        if not resume:
            raise InputError(f"--out {run}: already holds a run; pass --resume to continue it "
                             "or choose a new folder")
        if config is not None:
            a, b = asdict(config), asdict(saved)
            # a resumed run may be lengthened, or use another number of CPU threads
            for k in ("epochs", "max_minutes", "threads"):
                a.pop(k), b.pop(k)
            if a != b:
                raise InputError(f"--config differs from the run's config.json in {run}")
            saved.epochs, saved.max_minutes = config.epochs, config.max_minutes
            saved.threads = config.threads
            if world.main:
                atomic_write_text(run / "config.json", json.dumps(asdict(saved), indent=1))
        config = saved
    else:
        if resume and not ckpt_path.is_file():
            raise InputError(f"--resume: {run} holds no run to resume")
        config = (config or TrainConfig()).checked()
        if config.init:
            _init_weights(config)           # checked before any file is written
        if world.main:
            run.mkdir(parents=True, exist_ok=True)
            atomic_write_text(run / "config.json", json.dumps(asdict(config), indent=1))
    if config.threads:
        torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    # channels-last activations: ~15% faster CPU convolutions for these few-channel layers
    model = DeepAO(UNetConfig.from_dict(config.model)).to(dev).to(
        memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    rng = np.random.default_rng(config.seed)
    epoch0, steps, best = 0, 0, -1.0
    if resume and ckpt_path.is_file():
        ck = load_checkpoint(ckpt_path)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        _set_rng_state(rng, ck["rng"])
        torch.set_rng_state(ck["torch_rng"])
        epoch0, steps, best = ck["epoch"], ck["steps"], ck["best_ssim"]
    prior = model.cfg.prior     # the classical AO fed to a prior model, rendered per pair
    train_set = PairSet(data, "train", progress=progress,
                        footprint_ref_px=config.footprint_ref_px, prior=prior, compact=True)
    val_set = PairSet(data, "val", limit=config.val_limit, progress=progress,
                      footprint_ref_px=config.footprint_ref_px, prior=prior)
    if config.init and not (resume and ckpt_path.is_file()):
        with torch.random.fork_rng():       # the run's torch draws stay as they were
            model.load_state_dict(_init_weights(config, train_set))
    if world.size > 1:
        distributed.broadcast_state(model)
    metrics_csv = run / "metrics.csv"
    if world.main and not metrics_csv.is_file():
        with open(metrics_csv, "w", newline="") as f:
            csv.writer(f).writerow(FIELDS)
    t_start = time.perf_counter()
    stopped_early = False
    last = {}
    for epoch in range(epoch0, config.epochs):
        model.train()
        for g in opt.param_groups:
            g["lr"] = config.lr_at(epoch)
        order = rng.permutation(len(train_set))
        batch = min(config.batch, len(order))
        n_steps = len(order) // batch
        t0 = time.perf_counter()
        losses = []
        bar = tqdm(range(n_steps), desc=f"epoch {epoch + 1}/{config.epochs}", unit="step",
                   disable=not progress, leave=False)
        for s in bar:
            idx = np.sort(order[s * batch:(s + 1) * batch])
            d, n, a, r, pr = train_set.batch(idx, rng, config.crop, config.crop_candidates)
            if world.size > 1:      # every process drew the global batch; train on a share
                mine = world.share(len(idx))
                d, n, a, r = d[mine], n[mine], a[mine], r[mine]
                pr = None if pr is None else pr[mine]
            d, n, a, r, pr = _to(dev, d, n, a, r, pr)
            cl = torch.channels_last
            pred = model(d.contiguous(memory_format=cl), n.contiguous(memory_format=cl), r,
                         None if pr is None else pr.contiguous(memory_format=cl),
                         turns=config.turns)
            loss = ssim_loss(pred, a, config.l1_weight, config.l2_weight, config.gt_noise)
            if config.consistency_weight:
                t = int(rng.integers(1, 8))     # one of the 7 symmetries besides the identity
                dt, nt, pt = turn(d, n, pr, t)
                pred_t = unturn(model(dt.contiguous(memory_format=cl),
                                      nt.contiguous(memory_format=cl), r,
                                      None if pt is None else pt.contiguous(memory_format=cl)),
                                t)
                loss = 0.5 * (loss + ssim_loss(pred_t, a, config.l1_weight, config.l2_weight,
                                               config.gt_noise)) \
                    + config.consistency_weight * (pred - pred_t).square().mean()
            opt.zero_grad()
            loss.backward()
            if world.size > 1:
                distributed.average_gradients(model.parameters())
            opt.step()
            losses.append(loss.item())
            steps += 1
            bar.set_postfix(loss=f"{np.mean(losses[-50:]):.4f}")
        dt = time.perf_counter() - t0
        v = validate(model, val_set, device=dev, turns=config.turns)
        last = {"epoch": epoch + 1, "steps": steps, "train_loss": float(np.mean(losses)),
                "val_ssim": v["ssim"], "val_rmse": v["rmse"], "val_mae": v["mae"],
                "val_psnr": v["psnr"], "samples_per_s": n_steps * batch / dt,
                "seconds": dt}
        if not world.main:      # rank 0 writes the run folder
            if config.max_minutes and (time.perf_counter() - t_start) / 60 > config.max_minutes:
                stopped_early = epoch + 1 < config.epochs
                break
            continue
        with open(metrics_csv, "a", newline="") as f:
            csv.writer(f).writerow([last[k] for k in FIELDS])
        extra = {"dataset_recipe": manifest["recipe"], "train_config": asdict(config),
                 "epoch": epoch + 1, "val": v}
        if config.footprint_ref_px:
            extra["train_focal_px"] = config.footprint_ref_px
        if v["ssim"] > best:
            best = v["ssim"]
            save_model(run / "best.pt", model, extra)
        _atomic_torch_save({"model": model.state_dict(), "optimizer": opt.state_dict(),
                            "rng": _rng_state(rng), "torch_rng": torch.get_rng_state(),
                            "epoch": epoch + 1, "steps": steps, "best_ssim": best,
                            "config": asdict(config)}, ckpt_path)
        plot_curve(metrics_csv, run / "curve.png")
        if progress:
            print(f"epoch {epoch + 1}: loss {last['train_loss']:.4f}  val SSIM {v['ssim']:.4f} "
                  f"RMSE {v['rmse']:.4f}  {last['samples_per_s']:.1f} samples/s")
        if config.max_minutes and (time.perf_counter() - t_start) / 60 > config.max_minutes:
            stopped_early = epoch + 1 < config.epochs
            break
    return {"last": last, "best_val_ssim": best, "stopped_early": stopped_early,
            "run": str(run), "rank": world.rank, "world_size": world.size}
