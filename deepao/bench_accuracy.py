"""``deepao bench accuracy``: what accuracy costs in time, every method on the same G-buffers.

For each point (method × setting): SSIM, RMSE, MAE, PSNR, halo RMSE (within 3 px of depth
discontinuities) and crease RMSE (where GT < 0.7) against the dataset's ray-traced GT (the
conventions of ``deepao eval``, :mod:`deepao.engine.metrics`), a temporal-stability figure (mean |AO_t − AO_{t−1}| over
consecutive frames of each camera path, beside the same figure for the GT), wall ms per frame
(after warm-up, with ``finish()``), GL-timer ms where the driver reports it, and the renderer.
Outputs: ``report.md``, ``pareto.png`` (quality vs ms, log-time axis, Pareto front marked),
``ratios.json`` (time ratios between methods from the same run), ``grid.png`` (hard views) and
``figure.png`` (views of every scene: GT | DeepAO | GTAO high | HBAO high, each tile labelled
with its SSIM).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from deepao.bench import gl_timer_ms
from deepao.engine import exr, images
from deepao.engine.atomic import atomic_target, atomic_write_text
from deepao.engine.camera import Camera
from deepao.engine.errors import InputError

from deepao.engine.metrics import mean_metrics
from deepao.engine.ao_settings import PRESETS, calibration
from deepao.engine.prior import CLASSICAL
from deepao.training.dataset import build_scene, load_manifest

from deepao.training.metrics import image_metrics
from deepao.training.recipes import Recipe


def _points(quick: bool, model=None, variants=()):
    """(method, AmbientOcclusion arguments, setting, network facts or None) per point."""
    from deepao.engine.inference.model_file import installed
    shipped = _network(model)
    pts = [("deepao", {"backend": "compute"}, "compute fp32", shipped),
           ("deepao", {"backend": "compute", "fp16": True}, "compute fp16", None),
           ("deepao", {"backend": "compute", "fused": False}, "compute fp32 unfused", None),
           ("deepao", {"backend": "fragment"}, "fragment fp32", None),
           ("deepao", {"backend": "compute", "resolution": 0.5}, "compute fp32 half-res", None)]
    if model is None and installed("high"):     # the high preset's
        pts.insert(1, ("deepao", {"backend": "compute", "preset": "high"},
                       "compute fp32 high preset", _network(None, "high")))
    if not quick:           # each network also on the mirror image, the mean of both
        for _, kw, setting, _ in pts[:2]:
            if setting in ("compute fp32", "compute fp32 high preset"):
                pts.append(("deepao", dict(kw, turns=2), f"{setting}, 2 turns", None))
    for path in variants:       # width variants: other trained configs, same settings
        net = _network(path)
        setting = f"compute fp32 {net['label']}"
        if any(p[2] == setting for p in pts):
            raise InputError(f"--variants: {path} has the same label as another variant "
                             f"({net['label']}); every variant needs its own folder")
        pts.append(("deepao", {"backend": "compute", "model": net["frozen"]}, setting, net))
    for m in CLASSICAL:
        for preset in (("medium",) if quick else ("low", "medium", "high")):
            pts.append((m, {"preset": preset}, preset, None))
    if not quick:
        pts.append(("gtao", {"preset": "medium", "resolution": 0.5}, "medium half-res", None))
    return pts


def _network(path, preset: str = "medium"):
    """A network's frozen model (loaded once; ``None``: the shipped one of deepao quality
    ``preset``) and its facts: the
    file, parameters, MAC/pixel, and a label such as '[mirror: widths 4-8-16-32 up 32-16-8-4, no
    prior, 33,941 params]' (the model's folder first)."""
    from deepao.commands import load_frozen
    from deepao.training.infer import shipped_model_path
    from deepao.engine.prior import options
    from deepao.training.model import DeepAO, UNetConfig
    frozen = load_frozen(path, preset)
    cfg = UNetConfig.from_dict(frozen.meta["config"])
    name = "widths " + "-".join(str(w) for w in cfg.widths)
    if cfg.up_widths:
        name += " up " + "-".join(str(w) for w in cfg.up_widths)
    if cfg.prior:
        extra = options(cfg.prior, half="half-res")    # two priors of one preset differ
        name += f" + {cfg.prior['method']} {cfg.prior['preset']} prior" + \
            (f" ({', '.join(extra)})" if extra else "")
    else:
        name += ", no prior"
    params = DeepAO(cfg).n_parameters()
    # the model's folder names it too: two variants of one architecture are two points
    where = f"{Path(path).parent.name}: " if path else ""
    return {"frozen": frozen, "label": f"[{where}{name}, {params:,} params]",
            "architecture": name,
            "file": str(path) if path else f"shipped ({shipped_model_path().parent.name})"
            if preset == "medium" else f"shipped ({preset} preset)",
            "params": params,
            "macs_per_pixel": frozen.graph.macs_per_pixel()}


def spread_over_scenes(pairs: list, n: int) -> list:
    """At most ``n`` pairs, the same number from every scene (at least one each): the first
    ones of each scene in manifest order, so consecutive frames of a camera path stay together
    for the temporal figure. (The first ``n`` of the manifest would all be one scene.)"""
    by_scene: dict = {}
    for p in pairs:
        by_scene.setdefault(p["scene"], []).append(p)
    per = max(1, n // max(1, len(by_scene)))
    return [p for ps in by_scene.values() for p in ps[:per]]


RAYS = (8, 32, 128, 1024)          # the ray-traced rows' ray counts ((8, 64) with quick)


def bench_accuracy(data, out_dir, split="val", quick=False, model=None, rays=None,
                   max_pairs=None, assets=None, progress=True, variants=()) -> dict:
    from tqdm import tqdm

    from deepao.engine.ao_pass import AmbientOcclusion
    from deepao.engine.context import create_context, info, make_current
    from deepao.engine.groundtruth import GroundTruthRenderer

    data, out_dir = Path(data), Path(out_dir)
    rays = ((8, 64) if quick else RAYS) if rays is None else tuple(rays)
    if any(not isinstance(r, int) or r < 1 for r in rays):
        raise InputError(f"--rays {' '.join(map(str, rays))}: expected ray counts >= 1 "
                         "(none: no ray-traced rows)")
    manifest = load_manifest(data)
    pairs = [p for p in manifest["pairs"] if p["split"] == split and p["rotation"] == 0]
    if max_pairs or quick:
        pairs = spread_over_scenes(pairs, max_pairs or 4)
    if not pairs:
        raise InputError(f"{data}: no {split} pairs")
    out_dir.mkdir(parents=True, exist_ok=True)
    ctx = create_context()
    make_current(ctx)
    views = []
    for p in pairs:
        base = data / p["path"]
        views.append((p, exr.read_depth(base / "depth.exr"), exr.read_normal(base / "normal.exr"),
                      exr.read_ao(base / "ao.exr")))
    results = {}
    preds = {}
    # upload each view once; every GL method reads the same textures
    textures = [(ctx.texture(d.shape[::-1], 1, d.tobytes(), dtype="f4"),
                 ctx.texture(d.shape[::-1], 3, np.ascontiguousarray(n).tobytes(), dtype="f4"))
                for _, d, n, _ in views]

    def record(name, setting, aos, ms, gl_ms=None, network=None):
        rows = [image_metrics(a, v[3], v[1]) for a, v in zip(aos, views)]
        r = mean_metrics(rows)
        if network is not None:
            r["network"] = {k: v for k, v in network.items() if k not in ("frozen", "label")}
        unmeasured = gl_ms is not None and gl_timer_ms(gl_ms, ms) is None
        # a classical preset's calibration dataset (engine/calibration.json: per method)
        cal = calibration().get(name, {}).get(setting.split()[0], {}).get("dataset") \
            if name in PRESETS else None
        r.update(method=name, setting=setting, ms=ms, gl_ms=gl_timer_ms(gl_ms, ms),
                 gl_timer_saw_no_work=unmeasured, temporal=_temporal(views, aos),
                 calibrated_on=cal)
        results[f"{name} {setting}"] = r
        preds[f"{name} {setting}"] = aos

    points = _points(quick, model, variants)
    frozen_model = points[0][3]["frozen"]   # a .pt is frozen here: the GL runtime reads .deepao
    query = ctx.query(time=True)
    # every method's pass first, then the views one by one with every method timed in turn on
    # each (interleaved: a drift of the machine's speed reaches all methods alike, where
    # timing one method over all views, then the next, put up to 20 % between equal costs)
    passes = []
    for name, kw, setting, network in points:
        kw = dict(kw)
        try:
            # deepao runs the model under test, a variant's, or a shipped preset's
            extra = {"model": kw.pop("model", frozen_model)} \
                if name == "deepao" and "preset" not in kw else {}
            ao = AmbientOcclusion(ctx, name, radius=1.0, flip_y=False, **extra, **kw)
        except InputError as exc:
            print(f"skipping {name} {setting}: {exc}")
            continue
        passes.append((name, setting, network, ao, [], [], []))
    for (p, d, n, gt), (dt, nt) in tqdm(list(zip(views, textures)), unit="view",
                                          desc=f"{len(passes)} methods per view",
                                          disable=not progress):
        cam = Camera.of_pair(p)
        for _, _, _, ao, aos, times, gl_times in passes:
            ao.configure(radius=p["radius"])
            ao.render(dt, nt, cam)          # warm-up (compiles, allocates)
            ctx.finish()
            t0 = time.perf_counter()
            with query:
                tex = ao.render(dt, nt, cam)
            ctx.finish()
            times.append((time.perf_counter() - t0) * 1e3)
            if query.elapsed:
                gl_times.append(query.elapsed / 1e6)
            aos.append(np.frombuffer(tex.read(), np.float32).reshape(d.shape).copy())
    for name, setting, network, ao, aos, times, gl_times in passes:
        ao.release()
        record(name, setting, aos, float(np.median(times)),
               float(np.median(gl_times)) if gl_times else None, network)
    del query       # moderngl queries have no release(); freed with the context
    for dt, nt in textures:
        dt.release()
        nt.release()
    # torch CPU reference of the same model
    try:
        import torch

        from deepao.training.infer import run_torch, shipped_model_path
        from deepao.training.model import load_model
        tm = load_model(model if model and not str(model).endswith(".deepao") else
                        shipped_model_path())
        pr = None
        if tm.cfg.prior is not None:
            from deepao.engine.prior_pass import PriorRenderer
            pr = PriorRenderer(tm.cfg.prior, ctx)

        def torch_ao(p, d, n):
            """torch's AO of one view; a prior model's prior (GL) is rendered and timed too."""
            cam = Camera.of_pair(p)
            prior = None if pr is None else pr.render(d, n, cam, p["radius"])
            return run_torch(tm, d, n, p["radius"], cam.focal_px, prior=prior)

        aos, times = [], []
        for p, d, n, gt in views:
            torch_ao(p, d, n)
            t0 = time.perf_counter()
            aos.append(torch_ao(p, d, n))
            times.append((time.perf_counter() - t0) * 1e3)
        if pr is not None:
            pr.release()
        record("deepao", f"torch CPU ({torch.get_num_threads()} threads)"
               + (" + GL prior" if pr is not None else ""), aos, float(np.median(times)))
    except (ImportError, InputError) as exc:
        print(f"skipping torch: {exc}")
    # ray traced at several ray counts (CPU, Embree)
    recipe = Recipe.from_dict(manifest["recipe"])
    entries = {s.name: s for s in recipe.scenes}
    tracers = {}
    for n_rays in rays:
        aos, times = [], []
        for p, d, n, gt in views:
            if p["scene"] not in tracers:
                tracers[p["scene"]] = GroundTruthRenderer(ctx, build_scene(entries[p["scene"]],
                                                                           assets))
            t0 = time.perf_counter()
            aos.append(tracers[p["scene"]].render(Camera.of_pair(p), p["radius"], n_rays,
                                                  seed=p["seed"] + 17).ao)
            times.append((time.perf_counter() - t0) * 1e3)
        record("raytrace", f"{n_rays} rays (CPU)", aos, float(np.median(times)))
    for t in tracers.values():
        t.release()
    gt_temporal = _temporal(views, [v[3] for v in views])
    gl = info(ctx)
    report = {"renderer": str(gl), "rasteriser_threads": gl.rasteriser_threads,
              "data": data.name, "split": split,
              "pairs": len(views),
              "resolution": list(views[0][1].shape[::-1]), "gt_temporal": gt_temporal,
              "points": results, "ratios": _ratios(results)}
    _write(out_dir, report, views, preds)
    return report


def _temporal(views, aos):
    """Mean |AO_t − AO_{t−1}| over consecutive frames of the same camera path."""
    diffs = []
    for i in range(1, len(views)):
        a, b = views[i - 1][0], views[i][0]
        if a["scene"] == b["scene"] and a["camera"] == b["camera"] and \
                b["frame"] == a["frame"] + 1:
            m = (views[i][1] > 0) & (views[i - 1][1] > 0)
            if m.any():
                diffs.append(float(np.mean(np.abs(aos[i] - aos[i - 1])[m])))
    return float(np.mean(diffs)) if diffs else None


def _ratios(results):
    ref = results.get("deepao compute fp32")
    if not ref:
        return {}
    return {k: v["ms"] / ref["ms"] for k, v in results.items()}


def pareto_front(points):
    """Names of points not dominated in (lower ms, higher SSIM)."""
    front = []
    for k, v in points.items():
        if not any(o["ms"] <= v["ms"] and o["ssim"] >= v["ssim"] and
                   (o["ms"] < v["ms"] or o["ssim"] > v["ssim"]) for o in points.values()):
            front.append(k)
    return front


def _write(out_dir, report, views, preds):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = report["points"]
    front = set(pareto_front(pts))
    report["pareto_front"] = sorted(front, key=lambda k: pts[k]["ms"])
    fig, ax = plt.subplots(figsize=(8, 5))
    colors = {"deepao": "C3", "gtao": "C0", "hbao": "C1", "ssao": "C2", "crytek": "C4",
              "vbao": "C5",
              "raytrace": "C7"}
    for k, v in pts.items():
        ax.scatter(v["ms"], v["ssim"], color=colors.get(v["method"], "k"),
                   marker="*" if k in front else "o", s=120 if k in front else 40)
        ax.annotate(k, (v["ms"], v["ssim"]), fontsize=7, xytext=(3, 3),
                    textcoords="offset points")
    fr = sorted((pts[k]["ms"], pts[k]["ssim"]) for k in front)
    ax.plot([a for a, _ in fr], [b for _, b in fr], "k--", lw=0.8, label="Pareto front")
    ax.set_xscale("log")
    ax.set_xlabel("ms per frame (wall, log scale)")
    ax.set_ylabel("SSIM vs ray-traced GT")
    ax.set_title(f"{report['renderer'][:60]}\n{report['pairs']} {report['split']} views, "
                 f"{report['resolution'][0]}x{report['resolution'][1]}", fontsize=8)
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    with atomic_target(out_dir / "pareto.png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    lines = [f"Renderer: {report['renderer']} (llvmpipe is a CPU rasteriser: times are not GPU "
             "times)" + (f"; llvmpipe threads: {report['rasteriser_threads']}"
                         if report.get("rasteriser_threads") else ""),
             f"{report['pairs']} {report['split']} views at "
             f"{report['resolution'][0]}x{report['resolution'][1]}; GT temporal change "
             f"{report['gt_temporal']}", "",
             "| method | setting | SSIM | RMSE | MAE | PSNR | halo RMSE | crease RMSE | temporal Δ "
             "| ms (wall) | ms (GL timer) | ×deepao compute | Pareto | calibrated on |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, v in sorted(pts.items(), key=lambda kv: -kv[1]["ssim"]):
        t = "" if v["temporal"] is None else f"{v['temporal']:.4f}"
        g = "n/a¹" if v.get("gl_timer_saw_no_work") else \
            "" if v.get("gl_ms") is None else f"{v['gl_ms']:.1f}"
        lines.append(f"| {v['method']} | {v['setting']} | {v['ssim']:.4f} | {v['rmse']:.4f} | "
                     f"{v['mae']:.4f} | {v['psnr']:.2f} | {v['halo_rmse']:.4f} | "
                     f"{v['crease_rmse']:.4f} | {t} | {v['ms']:.1f} | {g} | "
                     f"{report['ratios'].get(k, float('nan')):.2f} | "
                     f"{'★' if k in front else ''} | {v.get('calibrated_on') or ''} |")
    lines += ["", "ms (wall): median over the views of one warm frame with `finish()`, the GL "
              "methods timed in turn on each view (interleaved); "
              "ms (GL timer): GL_TIME_ELAPSED around the same frame (empty for CPU methods); "
              "calibrated on: the dataset a classical preset's radius scale and power were "
              "fitted on (`deepao calibrate`, engine/calibration.json).",
              "¹ the timer query saw no work: this driver runs compute dispatches outside GL "
              "timer queries (llvmpipe does), so only the wall time measures them."]
    atomic_write_text(out_dir / "report.md", "\n".join(lines) + "\n")
    atomic_write_text(out_dir / "ratios.json", json.dumps(report["ratios"], indent=1))
    atomic_write_text(out_dir / "accuracy.json", json.dumps(report, indent=1))
    # hard views: the views with the lowest GT mean (most contact occlusion), per method
    order = np.argsort([float(np.mean(v[3])) for v in views])[:3]
    names = [k for k in sorted(pts) if not k.startswith("raytrace") or "1024" in k]
    rows = []
    for i in order:
        tiles = [images.to_uint8(views[i][3])] + [images.to_uint8(preds[k][i]) for k in names]
        rows.append(np.concatenate(tiles, axis=1))
    images.write_png(out_dir / "grid.png", np.concatenate(rows, axis=0))
    atomic_write_text(out_dir / "grid.txt", "columns: GT | " + " | ".join(names) + "\n")
    images.write_png(out_dir / "figure.png", figure(report, views, preds))


FIGURE_METHODS = ("deepao compute fp32", "gtao high", "hbao high")
FIGURE_VIEWS = 6


def figure(report, views, preds, methods=FIGURE_METHODS, n_views=FIGURE_VIEWS) -> np.ndarray:
    """The README's figure: ``n_views`` views spread over the scenes (round robin, evenly
    strided within each scene), one row each: GT | each of ``methods``; every tile says what it
    shows and its SSIM against the GT (the report's metric), the GT tile its scene. Methods the
    run lacks are left out."""
    methods = [m for m in methods if m in preds]
    by_scene: dict = {}
    for i, v in enumerate(views):
        by_scene.setdefault(v[0]["scene"], []).append(i)
    n_views = min(n_views, len(views))
    rounds = -(-n_views // len(by_scene))
    order = []
    for k in range(rounds):
        for idx in by_scene.values():
            i = idx[k * len(idx) // rounds]
            if len(order) < n_views and i not in order:
                order.append(i)
    rows = []
    for i in order:
        p, d, n, gt = views[i]
        tiles = [images.label(gt, ["ray-traced GT", p["scene"]])]
        for m in methods:
            name = "DeepAO" if m.startswith("deepao") else \
                m.split()[0].upper() + " " + " ".join(m.split()[1:])
            s = image_metrics(preds[m][i], gt, d)["ssim"]
            tiles.append(images.label(preds[m][i], [name, f"SSIM {s:.3f}"]))
        rows.append(np.concatenate(tiles, axis=1))
    return np.concatenate(rows, axis=0)


def variant_table(report_dirs) -> str:
    """Markdown: every network of the given ``bench accuracy`` reports (the shipped model and
    each ``--variants`` file) — parameters, MAC/pixel, then per report its compute-fp32 ms and
    SSIM / RMSE, the columns named by dataset and split. Every number comes from the reports'
    ``accuracy.json``; a network missing from a report gets an empty cell."""
    reports = []
    for d in report_dirs:
        f = Path(d) / "accuracy.json"
        if not f.is_file():
            raise InputError(f"{d}: no accuracy.json (a `deepao bench accuracy` output folder?)")
        reports.append(json.loads(f.read_text()))
    nets: dict = {}
    for k, rep in enumerate(reports):
        for point in rep["points"].values():
            net = point.get("network")
            if net is not None:
                row = nets.setdefault(net["file"], {"net": net, "cells": {}})
                row["cells"][k] = point
    if not nets:
        raise InputError("these reports hold no network points with their facts (re-run "
                         "`deepao bench accuracy`)")
    head = ["network", "file", "parameters", "MAC/pixel"]
    wheres = [f"{rep.get('data', '?')} {rep['split']}, {rep['pairs']} views" for rep in reports]
    for d, where in zip(report_dirs, wheres):
        if wheres.count(where) > 1:          # two runs on one split: name each run's folder
            where += f", `{Path(d).name}`"
        head += [f"GLSL ms ({where})", f"SSIM / RMSE ({where})"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    order = sorted(nets.values(), key=lambda r: -max(c["ssim"] for c in r["cells"].values()))
    for row in order:
        net = row["net"]
        cells = [net["architecture"], f"`{net['file']}`", f"{net['params']:,}",
                 f"{net['macs_per_pixel']:,.0f}"]
        for k in range(len(reports)):
            c = row["cells"].get(k)
            cells += ["", ""] if c is None else [f"{c['ms']:.1f}",
                                                 f"{c['ssim']:.4f} / {c['rmse']:.4f}"]
        lines.append("| " + " | ".join(cells) + " |")
    renderers = sorted({rep["renderer"] for rep in reports})
    lines += ["", "Times: compute fp32, median wall ms of one warm frame, on " +
              "; ".join(renderers) + " (each report's own run)."]
    return "\n".join(lines) + "\n"

