"""Calibrate the classical baselines against the ray-traced ground truth (as XeGTAO tuned
against its reference): for every method *and every preset*, a coarse grid over
(radius_scale, power) and then a finer grid around its best point, on training pairs spread
evenly over the training scenes, maximising mean SSIM − mean RMSE. The power is floored at
0.25 (see ``POWERS``); ``at_grid_edge`` marks optima on the grid's border; GTAO and VBAO are
fitted with the presets' tap spread and taps on the slice's line, which each of their
entries records (``step_power``, ``tap_plane``). Writes
``engine/calibration.json`` (atomically); methods not recalibrated keep their values, and each
preset names the dataset it was calibrated on (``datasets`` lists their pairs and scenes). Run
it with ``deepao calibrate --data DIR [--methods M ...]``."""

from __future__ import annotations

import itertools
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from deepao.engine import exr
from deepao.engine.atomic import atomic_write_text
from deepao.engine.ao_pass import CALIBRATION_FILE, PRESETS, AmbientOcclusion
from deepao.engine.ao_settings import SPREAD, step_power, tap_plane
from deepao.engine.camera import Camera
from deepao.engine.context import create_context
from deepao.engine.errors import InputError

RADIUS_SCALES = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0)
# Powers below 1/4 flatten any AO towards 1: SSIM then rewards switching a method off (we
# measured Crytek running to 0.085 when allowed), so the power is floored at the grid's start.
POWERS = (0.25, 0.35, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
REFINE = (0.85, 1.0, 1.15)      # second stage: these factors around the coarse optimum


def pick_pairs(manifest: dict, n_pairs: int) -> list:
    """``n_pairs`` training pairs spread over the training scenes (round robin over scenes,
    evenly strided within each), so no scene dominates the fit."""
    by_scene = defaultdict(list)
    for p in manifest["pairs"]:
        if p["split"] == "train":
            by_scene[p["scene"]].append(p)
    if not by_scene:
        raise InputError("the dataset has no training pairs to calibrate on")
    scenes = sorted(by_scene)
    per = -(-n_pairs // len(scenes))
    chosen = {s: by_scene[s][:: max(1, len(by_scene[s]) // per)][:per] for s in scenes}
    out = []
    for k in range(per):
        for s in scenes:
            if k < len(chosen[s]) and len(out) < n_pairs:
                out.append(chosen[s][k])
    return out


def calibrate(data, n_pairs: int = 36, out=CALIBRATION_FILE, methods=None, progress=True):
    from tqdm import tqdm

    from deepao.engine.metrics import image_metrics

    from deepao.training.dataset import load_manifest

    data = Path(data)
    m = load_manifest(data)
    unknown = sorted(set(methods or ()) - set(PRESETS))
    if unknown:
        raise InputError(f"--methods: unknown method(s) {', '.join(unknown)}; expected "
                         f"{', '.join(PRESETS)}")
    pick = pick_pairs(m, n_pairs)
    views = [(exr.read_depth(data / p["path"] / "depth.exr"),
              exr.read_normal(data / p["path"] / "normal.exr"),
              exr.read_ao(data / p["path"] / "ao.exr"), Camera.of_pair(p), p["radius"])
             for p in pick]
    ctx = create_context()
    texs = [(ctx.texture(d.shape[::-1], 1, d.tobytes(), dtype="f4"),
             ctx.texture(d.shape[::-1], 3, np.ascontiguousarray(n).tobytes(), dtype="f4"))
            for d, n, *_ in views]
    name = m["recipe"]["name"]
    result = {"objective": "mean SSIM - mean RMSE",
              "grid": {"radius_scale": list(RADIUS_SCALES), "power": list(POWERS),
                       "refine": list(REFINE)},
              "datasets": {}}
    if out and Path(out).is_file():          # keep methods not recalibrated this time
        old = upgrade(json.loads(Path(out).read_text()))
        result.update({k: v for k, v in old.items() if k in PRESETS})
        result["datasets"] = dict(old.get("datasets", {}))
    # where each method was calibrated: its presets name a dataset described here
    result["datasets"][name] = {"pairs": len(views), "scenes": sorted({p["scene"] for p in pick})}
    jobs = [(meth, pre) for meth in (methods or PRESETS) for pre in PRESETS[meth]]

    def score(ao, rs, pw):
        scores = []
        for (d, n, gt, cam, r), (dt, nt) in zip(views, texs):
            ao.configure(radius=r, radius_scale=rs, power=pw)
            tex = ao.render(dt, nt, cam)
            scores.append(image_metrics(np.frombuffer(tex.read(), np.float32).reshape(d.shape),
                                        gt))
        s = float(np.mean([x["ssim"] for x in scores]))
        e = float(np.mean([x["rmse"] for x in scores]))
        return s - e, rs, pw, s, e

    n_eval = len(RADIUS_SCALES) * len(POWERS) + len(REFINE) ** 2 - 1
    bar = tqdm(total=len(jobs) * n_eval, desc="calibrating", unit="setting",
               disable=not progress)
    try:
        for meth, pre in jobs:
            ao = AmbientOcclusion(ctx, meth, radius=1.0, preset=pre, flip_y=False)
            spread, on_slice = step_power(ao.settings), tap_plane(ao.settings)
            best = None
            for rs, pw in itertools.product(RADIUS_SCALES, POWERS):
                cand = score(ao, rs, pw)
                best = cand if best is None or cand[0] > best[0] else best
                bar.update()
            _, rs0, pw0, *_ = best
            # around the optimum; at the power floor the clamped candidates coincide: score once
            fine = {(round(rs0 * fr, 4), round(max(POWERS[0], pw0 * fp), 4))
                    for fr, fp in itertools.product(REFINE, REFINE)} - {(rs0, pw0)}
            for rs, pw in sorted(fine):
                cand = score(ao, rs, pw)
                best = cand if cand[0] > best[0] else best
            bar.update(len(REFINE) ** 2 - 1)
            ao.release()
            # the coarse optimum on the grid's border: the true one may lie outside it
            on_edge = rs0 in (RADIUS_SCALES[0], RADIUS_SCALES[-1]) \
                or pw0 in (POWERS[0], POWERS[-1])
            entry = {"radius_scale": best[1], "power": best[2], "calibrated_on": pre,
                     "dataset": name}
            if meth in SPREAD:                  # the taps it was fitted with
                entry["step_power"] = spread
                entry["tap_plane"] = on_slice
            result.setdefault(meth, {})[pre] = {
                **entry,
                "train_ssim": best[3], "train_rmse": best[4], "at_grid_edge": bool(on_edge)}
            bar.set_postfix_str(f"{meth}-{pre}: r×{best[1]} p {best[2]} SSIM {best[3]:.3f}")
    finally:
        bar.close()
        for dt, nt in texs:
            dt.release()
            nt.release()
    used = {v["dataset"] for meth in PRESETS for v in result.get(meth, {}).values()}
    result["datasets"] = {k: v for k, v in result["datasets"].items() if k in used}
    atomic_write_text(out, json.dumps(result, indent=1))
    from deepao.engine.ao_pass import calibration
    calibration.cache_clear()
    return result


def upgrade(result: dict) -> dict:
    """A calibration file from before per-method provenance (one top-level dataset, pairs and
    scenes for every method) in today's layout: its methods name that dataset."""
    if "datasets" in result or "dataset" not in result:
        return result
    r = {k: v for k, v in result.items() if k not in ("dataset", "pairs", "scenes")}
    r["datasets"] = {result["dataset"]: {"pairs": result.get("pairs"),
                                         "scenes": result.get("scenes", [])}}
    for meth in PRESETS:
        for v in r.get(meth, {}).values():
            v.setdefault("dataset", result["dataset"])
    return r


def format_calibration(result: dict) -> str:
    result = upgrade(result)
    lines = [f"objective {result['objective']}; training pairs per dataset: " + ", ".join(
                 f"{k} {v['pairs']} pairs of {len(v['scenes'])} scenes"
                 for k, v in result.get("datasets", {}).items()),
             "", "| method | preset | calibrated on | radius scale | power | taps | "
                 "train SSIM | train RMSE |",
             "|---|---|---|---|---|---|---|---|"]
    for meth in PRESETS:
        for pre, v in result.get(meth, {}).items():
            edge = " (grid edge)" if v.get("at_grid_edge") else ""
            # a spread method calibrated before the presets spread their taps: uniform (1),
            # at texel centres
            spread = f"spread {v.get('step_power', 1.0)}" + (
                ", on the slice" if v.get("tap_plane") else "") if meth in SPREAD else "—"
            lines.append(f"| {meth} | {pre} | {v.get('dataset', '?')} | {v['radius_scale']} | "
                         f"{v['power']}{edge} | {spread} | {v['train_ssim']:.4f} | "
                         f"{v['train_rmse']:.4f} |")
    return "\n".join(lines)
