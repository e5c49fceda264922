"""``deepao eval``: SSIM, RMSE, MAE and PSNR of a model on a dataset split, per scene and
overall, beside the GT-vs-GT ceiling (SSIM of two independent ray-traced GTs of the same view,
re-rendered here at the dataset's ray count with another seed) and, on request, the
visible-geometry ceiling (the GT traced again against only the triangles the view shows) and
the depth-buffer reference (traced against only the surface its depth buffer holds), to
JSON and a side-by-side PNG (depth | normal | prediction | GT | |error|)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from deepao.engine import images
from deepao.engine.atomic import atomic_write_text
from deepao.engine.camera import Camera
from deepao.engine.errors import InputError
from deepao.engine.metrics import (CREASE_AO, EDGE_REL, HALO_PX, REGION_KEYS,
                                   mean_metrics)
from deepao.engine.prior import CLASSICAL

from .data import PairSet
from .dataset import build_scene, load_manifest

from .metrics import image_metrics
from .recipes import SPLITS
from .recipes import Recipe


def gt_ceiling(folder: Path, manifest: dict, pairs: list, n: int, assets=None,
               progress=False) -> dict:
    """Per-scene mean SSIM/RMSE between the stored GT and an independent re-render (seed + 1)."""
    from tqdm import tqdm

    from deepao.engine import exr
    from deepao.engine.context import create_context
    from deepao.engine.groundtruth import GroundTruthRenderer

    entries, by_scene = _ceiling_views(manifest, pairs, n)
    ctx = create_context()
    out = {}
    bar = tqdm(total=sum(map(len, by_scene.values())), desc="GT-vs-GT ceiling", unit="view",
               disable=not progress, leave=False)
    for scene_name, ps in by_scene.items():
        scene = build_scene(entries[scene_name], assets)
        gtr = GroundTruthRenderer(ctx, scene)
        vals = []
        for p in ps:
            bar.update()
            cam = Camera.of_pair(p)
            b = gtr.render(cam, p["radius"], p["rays"], seed=p["seed"] + 1).ao
            a = exr.read_ao(folder / p["path"] / "ao.exr")
            vals.append(image_metrics(b, a))
        gtr.release()
        out[scene_name] = {"ssim": float(np.mean([v["ssim"] for v in vals])),
                           "rmse": float(np.mean([v["rmse"] for v in vals])),
                           "views": len(vals), "rays": ps[0]["rays"]}
    bar.close()
    return out


def _ceiling_views(manifest: dict, pairs: list, n: int) -> tuple[dict, dict]:
    """The recipe's scene entries by name, and about ``n`` of ``pairs``' unrotated views for a
    ceiling: as many of each scene's, spread over them, by scene."""
    recipe = Recipe.from_dict(manifest["recipe"])
    by_scene: dict = {}
    for p in pairs:
        if p["rotation"] == 0:
            by_scene.setdefault(p["scene"], []).append(p)
    per_scene = max(1, n // max(1, len(by_scene)))
    return ({s.name: s for s in recipe.scenes},
            {sc: ps[::max(1, len(ps) // per_scene)][:per_scene] for sc, ps in by_scene.items()})


def _retraced(folder: Path, manifest: dict, pairs: list, n: int, occluders, desc: str,
              facts: dict, assets=None, progress=False) -> dict:
    """Per-scene mean SSIM/RMSE between the stored GT and the AO traced again, at the GT's
    rays and seed, from the same primary hits but against ``occluders(tracer, camera, hits)``
    (a tracer over some of what the view holds), so the two differ only by the occluders
    left out. ``hidden_share``: the share of the GT's occlusion (sum of 1 − AO) that the
    re-trace does not cast (negative where it casts more); ``facts`` are added to every
    scene's entry (the re-trace's own settings)."""
    from tqdm import tqdm

    from deepao.engine import exr
    from deepao.engine.raytrace import AOTracer

    entries, by_scene = _ceiling_views(manifest, pairs, n)
    out = {}
    bar = tqdm(total=sum(map(len, by_scene.values())), desc=desc, unit="view",
               disable=not progress, leave=False)
    for scene_name, ps in by_scene.items():
        tracer = AOTracer(build_scene(entries[scene_name], assets))
        vals, occ, occ_seen = [], 0.0, 0.0
        for p in ps:
            bar.update()
            cam = Camera.of_pair(p)
            gt = exr.read_ao(folder / p["path"] / "ao.exr")
            depth = exr.read_depth(folder / p["path"] / "depth.exr")
            hits = tracer.primary(cam)
            m = hits.mask       # every hit, in the GT's order: the same rays per pixel
            seen = np.ones(gt.shape, np.float32)
            seen[m] = occluders(tracer, cam, hits).ambient_occlusion(
                hits.position[m], hits.normal[m], p["radius"], p["rays"], seed=p["seed"])
            seen = np.where(depth > 0, seen, 1.0)   # as the GT: 1 where the G-buffer has none
            vals.append(image_metrics(seen, gt))
            occ += float((1.0 - gt).sum())
            occ_seen += float((1.0 - seen).sum())
        out[scene_name] = {"ssim": float(np.mean([v["ssim"] for v in vals])),
                           "rmse": float(np.mean([v["rmse"] for v in vals])),
                           "hidden_share": 1.0 - occ_seen / occ if occ > 0 else 0.0,
                           "views": len(vals), "rays": ps[0]["rays"], **facts}
    bar.close()
    return out


def visible_ceiling(folder: Path, manifest: dict, pairs: list, n: int, assets=None,
                    supersample: int = 4, progress=False) -> dict:
    """The AO traced against only the triangles that each view shows
    (:meth:`~deepao.engine.raytrace.AOTracer.visible_only`), scored against the GT
    (:func:`_retraced`): the most that a method could reach which knows every visible surface
    and guesses nothing behind them; ``hidden_share`` is the occlusion only hidden geometry
    casts."""
    return _retraced(folder, manifest, pairs, n,
                     lambda tracer, cam, hits: tracer.visible_only(cam, supersample),
                     "visible-geometry ceiling", {"supersample": supersample}, assets, progress)


def depth_buffer_reference(folder: Path, manifest: dict, pairs: list, n: int, assets=None,
                           break_ratio: float | None = None, progress=False) -> dict:
    """The AO traced against only the surface each view's depth buffer holds
    (:meth:`~deepao.engine.raytrace.AOTracer.depth_buffer_only`), scored against the GT
    (:func:`_retraced`): what a screen-space method reaches that reads the depth buffer
    exactly, as a thin surface, with every ray and guesses nothing behind it."""
    from deepao.engine.raytrace import DEPTH_BREAK

    ratio = DEPTH_BREAK if break_ratio is None else break_ratio
    return _retraced(folder, manifest, pairs, n,
                     lambda tracer, cam, hits: tracer.depth_buffer_only(hits, ratio),
                     "depth-buffer reference", {"break_ratio": ratio}, assets, progress)


def evaluate(model, data, split: str = "val", out_dir=None, ceiling_pairs: int = 8,
             assets=None, progress=True, visible_pairs: int = 0,
             depth_buffer_pairs: int = 0, turns: int = 1) -> dict:
    """Metrics of ``model`` (run with ``turns``: 2 for the mean of each view's AO and its
    mirror's) on ``split`` of dataset ``data``, per scene and overall, with the references
    asked for; with ``out_dir``, also written there as eval.json and eval.png."""
    from deepao.engine.ao_settings import check_turns

    check_turns(turns, "--turns")
    data = Path(data)
    for flag, v in (("--ceiling-pairs", ceiling_pairs), ("--visible-pairs", visible_pairs),
                    ("--depth-buffer-pairs", depth_buffer_pairs)):
        if v < 0:
            raise InputError(f"{flag} {v}: expected a number of views >= 0 (0 = skip)")
    manifest = load_manifest(data)
    if split not in SPLITS:
        raise InputError(f"--split {split!r}: expected one of {', '.join(SPLITS)}")
    # each pair's R scaled for its focal length, as inference does (1 at the training one)
    ps = PairSet(data, split, rotations=(0, 90, 180, 270), progress=progress,
                 footprint_ref_px=getattr(model, "train_focal_px", None),
                 prior=model.cfg.prior)
    rows = []
    preds = []
    model.eval()
    with torch.no_grad():
        for s in range(0, len(ps), 8):
            idx = np.arange(s, min(s + 8, len(ps)))
            d, n, a, r, pr = ps.batch(idx)
            p = model(d, n, r, pr, turns=turns).numpy()
            for j, i in enumerate(idx):
                m = image_metrics(p[j, 0], ps.ao[i, 0], ps.depth[i, 0])
                m["scene"] = ps.scene[i]
                rows.append(m)
                if len(preds) < 6 and ps.pairs[i]["rotation"] == 0:
                    preds.append((i, p[j, 0]))
    scenes = sorted({r["scene"] for r in rows})
    per_scene = {sc: mean_metrics([r for r in rows if r["scene"] == sc]) for sc in scenes}
    for sc in scenes:
        per_scene[sc]["pairs"] = sum(r["scene"] == sc for r in rows)
    overall = mean_metrics(rows)
    result = {"split": split, "pairs": len(rows), "turns": turns, "overall": overall,
              "per_scene": per_scene,
              "metric_definitions": "SSIM: Gaussian window 11, sigma 1.5, data range 1, "
                                    "c1=1e-4, c2=9e-4, valid; RMSE = sqrt(mean squared error); "
                                    "MAE = mean absolute error; PSNR = 10 log10(1/MSE); "
                                    f"halo RMSE: within {HALO_PX} px of a depth "
                                    f"discontinuity (> {EDGE_REL:.0%} jump); crease RMSE: "
                                    f"where GT < {CREASE_AO}"}
    if ceiling_pairs:
        ceil = gt_ceiling(data, manifest, ps.pairs, ceiling_pairs, assets, progress)
        result["gt_vs_gt"] = ceil
        for sc, c in ceil.items():
            per_scene[sc]["gt_vs_gt_ssim"] = c["ssim"]
        result["overall"]["gt_vs_gt_ssim"] = float(np.mean([c["ssim"] for c in ceil.values()]))
    for count, key, fn in ((visible_pairs, "visible_only", visible_ceiling),
                           (depth_buffer_pairs, "depth_buffer_only", depth_buffer_reference)):
        if not count:
            continue
        ref = fn(data, manifest, ps.pairs, count, assets, progress=progress)
        result[key] = ref
        for sc, c in ref.items():
            per_scene[sc][f"{key}_ssim"] = c["ssim"]
        result["overall"][f"{key}_ssim"] = float(np.average(     # per view, as SSIM
            [c["ssim"] for c in ref.values()], weights=[c["views"] for c in ref.values()]))
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out_dir / "eval.json", json.dumps(result, indent=1))
        tiles = []
        for i, p in preds:
            err = np.abs(p - ps.ao[i, 0])
            row = [np.repeat(images.depth_to_rgb(ps.depth[i, 0])[..., None], 3, -1),
                   images.normal_to_rgb(ps.normal[i].transpose(1, 2, 0)),
                   np.repeat(images.to_uint8(p)[..., None], 3, -1),
                   np.repeat(images.to_uint8(ps.ao[i, 0])[..., None], 3, -1),
                   np.repeat(images.to_uint8(err, 0, 0.5)[..., None], 3, -1)]
            tiles.append(np.concatenate(row, axis=1))
        if tiles:
            images.write_png(out_dir / "eval.png", np.concatenate(tiles, axis=0))
    return result


def evaluate_baselines(data, split: str = "val", methods=CLASSICAL,
                       preset: str = "medium", progress=True) -> dict:
    """The calibrated classical methods on the same pairs and metrics as :func:`evaluate`."""
    from tqdm import tqdm

    from deepao.engine import exr
    from deepao.engine.ao_pass import AmbientOcclusion
    from deepao.engine.context import create_context

    data = Path(data)
    manifest = load_manifest(data)
    views = []   # read every pair once, for all methods
    for p in tqdm([p for p in manifest["pairs"] if p["split"] == split], desc="loading",
                  disable=not progress, leave=False):
        base = data / p["path"]
        views.append((p, Camera.of_pair(p), exr.read_depth(base / "depth.exr"),
                      exr.read_normal(base / "normal.exr"), exr.read_ao(base / "ao.exr")))
    ctx = create_context()
    out = {}
    for method in methods:
        rows = []
        ao = AmbientOcclusion(ctx, method, radius=1.0, preset=preset)
        for p, cam, d, n, gt in tqdm(views, desc=method, disable=not progress, leave=False):
            ao.configure(radius=p["radius"])
            rows.append(image_metrics(ao.render_arrays(d, n, cam), gt, d))
        ao.release()
        out[f"{method}-{preset}"] = mean_metrics(rows)
        out[f"{method}-{preset}"]["pairs"] = len(rows)
    return out


def write_report(result: dict, out_dir) -> None:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_dir / "eval.json", json.dumps(result, indent=1))


def format_table(result: dict) -> str:
    def opt(v):
        return "" if v is None else f"{v:.4f}"

    def region(m):
        return " | ".join(opt(m.get(k)) for k in REGION_KEYS)

    turns = result.get("turns", 1)
    lines = [f"{result['split']} split" + (", the network in 2 turns" if turns == 2 else ""),
             "| scene | pairs | SSIM | GT-vs-GT SSIM | visible-only SSIM | depth-buffer-only SSIM "
             "| RMSE | MAE | PSNR | halo RMSE | crease RMSE |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for sc, m in list(result["per_scene"].items()) + [("**overall**", result["overall"])]:
        refs = " | ".join(opt(m.get(k)) for k in ("gt_vs_gt_ssim", "visible_only_ssim",
                                                  "depth_buffer_only_ssim"))
        lines.append(f"| {sc} | {m.get('pairs', result['pairs'])} | {m['ssim']:.4f} | "
                     f"{refs} | {m['rmse']:.4f} | {m['mae']:.4f} | {m['psnr']:.2f} | "
                     f"{region(m)} |")
    for name, m in result.get("baselines", {}).items():
        from deepao.engine.ao_settings import calibration
        cal = "calibrated" if name.split("-")[0] in calibration() else "not calibrated"
        lines.append(f"| baseline {name} ({cal}) | {m['pairs']} | {m['ssim']:.4f} | | | | "
                     f"{m['rmse']:.4f} | {m['mae']:.4f} | {m['psnr']:.2f} | {region(m)} |")
    return "\n".join(lines)
