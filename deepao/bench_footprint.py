"""``deepao bench footprint``: the network's accuracy against the focal length in pixels of the
image it runs on, and what the radius compensation of :mod:`deepao.engine.footprint` recovers.

For views of the dataset's validation (or test) scenes, G-buffer and GT are rendered again at a
narrower field of view, so that an image of the dataset's size has ``r`` times the training
focal length: the centre of the same view at ``r`` times the resolution (r = 2: 512² at the
dataset's 50° from a 256² recipe; r = 4.2: 1080p at 50°). On each, the model (torch on the CPU;
the GLSL backends give the same radius and agree to 1e-4, tests/test_footprint.py) runs with
R·r^e for several exponents e (e = 0: no compensation), beside the calibrated GTAO and HBAO
(medium). Writes ``report.md``, ``footprint.json`` and ``footprint.png`` (SSIM and RMSE against
r) to the output folder.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from deepao.engine.atomic import atomic_target, atomic_write_text
from deepao.engine.camera import Camera
from deepao.engine.errors import InputError

from deepao.training.dataset import build_scene, load_manifest
from deepao.training.recipes import Recipe

RATIOS = (1.0, 2.0, 4.2)
EXPONENTS = (0.0, 0.25, 0.5, 0.75, 1.0)


def narrowed(camera: Camera, ratio: float) -> Camera:
    """The same camera and image size with ``ratio`` times its focal length in pixels."""
    d = camera.to_dict()
    d["fov_y"] = 2 * math.degrees(math.atan(math.tan(math.radians(camera.fov_y) / 2) / ratio))
    return Camera.from_dict(d)


def bench_footprint(data, out_dir, split="val", model=None, ratios=RATIOS, exponents=EXPONENTS,
                    views=8, rays=4096, assets=None, progress=True) -> dict:
    from tqdm import tqdm

    from deepao.engine.ao_pass import AmbientOcclusion
    from deepao.engine.context import create_context, info
    from deepao.engine.footprint import train_focal_px
    from deepao.engine.groundtruth import GroundTruthRenderer
    from deepao.engine.metrics import image_metrics

    from deepao.bench_accuracy import spread_over_scenes
    from deepao.training.infer import run_torch, shipped_model_path
    from deepao.training.model import load_model

    if not ratios or any(not (r > 0 and math.isfinite(r)) for r in ratios):
        raise InputError(f"--ratios must be numbers > 0, got {list(ratios)}")
    if not exponents or any(not (0 <= e <= 2) for e in exponents):
        raise InputError(f"--exponents must be numbers in [0, 2], got {list(exponents)}")
    if views < 1 or rays < 1:
        raise InputError(f"--views and --rays must be >= 1, got {views} and {rays}")
    data = Path(data)
    manifest = load_manifest(data)
    recipe = Recipe.from_dict(manifest["recipe"])
    m = load_model(model or shipped_model_path())
    f_train = m.train_focal_px
    if f_train is None:
        raise InputError(f"--model {model or shipped_model_path()}: its training focal length "
                         "is not recorded (a model trained on mixed FOVs?), so there is no "
                         "compensation to measure")
    if train_focal_px(manifest["recipe"]) is None:
        raise InputError(f"--data {data}: its recipe has no single focal length (fov_range)")
    pairs = [p for p in manifest["pairs"] if p["split"] == split and p["rotation"] == 0]
    if not pairs:
        raise InputError(f"--data {data}: no rotation-0 pairs in split {split!r}")
    pairs = spread_over_scenes(pairs, views)
    entries = {e.name: e for e in recipe.scenes}
    ctx = create_context()
    renderers: dict = {}
    classical = {meth: AmbientOcclusion(ctx, meth, radius=1.0, preset="medium")
                 for meth in ("gtao", "hbao")}
    prior_r = None      # a prior model's classical prior, rendered per view
    if m.cfg.prior is not None:
        from deepao.engine.prior_pass import PriorRenderer
        prior_r = PriorRenderer(m.cfg.prior, ctx)
    rows = {}          # (ratio, method) -> list of metrics
    bar = tqdm(total=len(ratios) * len(pairs), desc="footprint views", disable=not progress)
    for r in ratios:
        for p in pairs:
            if p["scene"] not in renderers:
                renderers[p["scene"]] = GroundTruthRenderer(
                    ctx, build_scene(entries[p["scene"]], assets))
            base = Camera.of_pair(p)
            cam = narrowed(base, r * f_train / base.focal_px)
            gt = renderers[p["scene"]].render(cam, p["radius"], rays, seed=p["seed"])
            d, n = gt.gbuffer.depth, gt.gbuffer.normal
            prior = None if prior_r is None else prior_r.render(d, n, cam, p["radius"])
            for e in exponents:
                ao = run_torch(m, d, n, p["radius"], cam.focal_px, footprint_exponent=e,
                               prior=prior)
                rows.setdefault((r, f"deepao e={e:g}"), []).append(image_metrics(ao, gt.ao))
            for meth, pas in classical.items():
                pas.configure(radius=p["radius"])
                rows.setdefault((r, f"{meth} medium"), []).append(
                    image_metrics(pas.render_arrays(d, n, cam), gt.ao))
            bar.update()
    bar.close()
    if prior_r is not None:
        prior_r.release()
    for pas in classical.values():
        pas.release()
    for g in renderers.values():
        g.release()
    table = [{"ratio": r, "focal_px": r * f_train, "method": k,
              **{q: float(np.mean([x[q] for x in v])) for q in ("ssim", "rmse", "mae")}}
             for (r, k), v in rows.items()]
    best = {}
    for r in ratios:
        net = [t for t in table if t["ratio"] == r and t["method"].startswith("deepao")]
        best[str(r)] = {"ssim": max(net, key=lambda t: t["ssim"])["method"],
                        "rmse": min(net, key=lambda t: t["rmse"])["method"]}
    report = {"renderer": str(info(ctx)), "split": split, "views": len(pairs), "rays": rays,
              "size": [pairs[0]["view"]["width"], pairs[0]["view"]["height"]],
              "model": str(model) if model else "the shipped model", "train_focal_px": f_train,
              "rows": table, "best_exponent": best}
    _write(Path(out_dir), report)
    return report


def _write(out_dir: Path, report: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_dir / "footprint.json", json.dumps(report, indent=1))
    rows = report["rows"]
    methods = list(dict.fromkeys(t["method"] for t in rows))
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for k in methods:
        pts = sorted((t["ratio"], t["ssim"], t["rmse"]) for t in rows if t["method"] == k)
        style = "-o" if k.startswith("deepao") else "--s"
        for a, j in ((ax[0], 1), (ax[1], 2)):
            a.plot([x[0] for x in pts], [x[j] for x in pts], style, label=k, ms=4)
    ratios = sorted({t["ratio"] for t in rows})
    for a, what in ((ax[0], "SSIM"), (ax[1], "RMSE")):
        a.set_xscale("log")
        a.set_xticks(ratios, [f"{r:g}" for r in ratios])
        a.minorticks_off()
        a.set_xlabel("focal length / training focal length (log)")
        a.set_ylabel(what)
        a.grid(alpha=0.3, which="both")
    ax[0].legend(fontsize=7)
    fig.suptitle(f"{report['views']} {report['split']} views, {report['size'][0]}x"
                 f"{report['size'][1]}, {report['rays']}-ray GT; deepao e: R·r^e", fontsize=9)
    fig.tight_layout()
    with atomic_target(out_dir / "footprint.png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    lines = [f"Renderer: {report['renderer']} (GTAO/HBAO; the network runs in torch on the CPU)",
             f"{report['views']} {report['split']} views at {report['size'][0]}x"
             f"{report['size'][1]}, GT {report['rays']} rays; model {report['model']} "
             f"(training focal length {report['train_focal_px']:.1f} px). r = focal length / "
             "training focal length; deepao e = the network given R·r^e.", "",
             "| r | focal px | method | SSIM | RMSE | MAE |", "|---|---|---|---|---|---|"]
    for t in rows:
        lines.append(f"| {t['ratio']:g} | {t['focal_px']:.0f} | {t['method']} | "
                     f"{t['ssim']:.4f} | {t['rmse']:.4f} | {t['mae']:.4f} |")
    lines += ["", "Best exponent per r: " + "; ".join(
        f"r {r}: SSIM {b['ssim']}, RMSE {b['rmse']}" for r, b in
        report["best_exponent"].items())]
    (out_dir / "report.md").write_text("\n".join(lines) + "\n")
