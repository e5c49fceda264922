"""Calibrate the classical baselines against the ray-traced ground truth (as XeGTAO tuned
against its reference): a grid over (radius_scale, power) per method and preset on training
pairs, maximising mean SSIM − mean RMSE. Writes ``engine/calibration.json``."""

from __future__ import annotations

import itertools
import json
import os
from pathlib import Path

import numpy as np

from . import exr
from .ao_pass import CALIBRATION_FILE, PRESETS, AmbientOcclusion
from .camera import Camera
from .context import create_context
from .errors import InputError

RADIUS_SCALES = (0.75, 1.0, 1.25, 1.5)
POWERS = (0.75, 1.0, 1.5, 2.0)
CALIBRATED_PRESET = "medium"   # its values apply to every preset of the method


def calibrate(data, n_pairs: int = 8, out=CALIBRATION_FILE, methods=None, progress=True):
    from tqdm import tqdm

    from .metrics import image_metrics

    data = Path(data)
    m = json.loads((data / "manifest.json").read_text())
    pairs = [p for p in m["pairs"] if p["split"] == "train"]
    if not pairs:
        raise InputError(f"{data}: no training pairs to calibrate on")
    pick = pairs[:: max(1, len(pairs) // n_pairs)][:n_pairs]
    views = [(exr.read_depth(data / p["path"] / "depth.exr"),
              exr.read_normal(data / p["path"] / "normal.exr"),
              exr.read_ao(data / p["path"] / "ao.exr"), Camera.of_pair(p), p["radius"])
             for p in pick]
    ctx = create_context()
    texs = [(ctx.texture(d.shape[::-1], 1, d.tobytes(), dtype="f4"),
             ctx.texture(d.shape[::-1], 3, np.ascontiguousarray(n).tobytes(), dtype="f4"))
            for d, n, *_ in views]
    result = {"dataset": m["recipe"]["name"], "pairs": len(views),
              "objective": "mean SSIM - mean RMSE"}
    jobs = [(meth, CALIBRATED_PRESET) for meth in (methods or PRESETS)]
    for meth, pre in tqdm(jobs, desc="calibrating", disable=not progress):
        best = None
        ao = AmbientOcclusion(ctx, meth, radius=1.0, preset=pre, flip_y=False)
        for rs, pw in itertools.product(RADIUS_SCALES, POWERS):
            scores = []
            for (d, n, gt, cam, r), (dt, nt) in zip(views, texs):
                ao.configure(radius=r, radius_scale=rs, power=pw)
                tex = ao.render(dt, nt, cam)
                a = np.frombuffer(tex.read(), np.float32).reshape(d.shape)
                scores.append(image_metrics(a, gt))
            s = float(np.mean([x["ssim"] for x in scores]))
            e = float(np.mean([x["rmse"] for x in scores]))
            if best is None or s - e > best[0]:
                best = (s - e, rs, pw, s, e)
        ao.release()
        for p_name in PRESETS[meth]:
            result.setdefault(meth, {})[p_name] = {
                "radius_scale": best[1], "power": best[2], "calibrated_on": pre,
                "train_ssim": best[3], "train_rmse": best[4]}
    for dt, nt in texs:
        dt.release()
        nt.release()
    tmp = Path(out).with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1))
    os.replace(tmp, out)
    from .ao_pass import calibration
    calibration.cache_clear()
    return result
