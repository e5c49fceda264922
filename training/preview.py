"""``deepao dataset preview``: a PNG contact sheet (depth, normal, AO rows, as the paper's
Fig. 4) and per-split statistics (AO histogram, coverage, depth ranges)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from deepao.engine import exr, images
from deepao.engine.atomic import atomic_write_text

from .dataset import load_manifest
from .recipes import SPLITS


def pick_pairs(manifest: dict, split: str, n: int) -> list:
    """Up to ``n`` pairs of ``split``, spread over scenes (rotation 0, one per camera first)."""
    pairs = [p for p in manifest["pairs"] if p["split"] == split and p["rotation"] == 0]
    by_scene = {}
    for p in pairs:
        by_scene.setdefault(p["scene"], []).append(p)
    # per scene: every (len/4)-th pair first (one per camera path), then the rest; no repeats
    orders = {}
    for s, v in by_scene.items():
        step = max(1, len(v) // 4)
        first = range(0, len(v), step)
        orders[s] = list(first) + [i for i in range(len(v)) if i % step]
    out, k = [], 0
    while len(out) < n and any(k < len(v) for v in by_scene.values()):
        for s, v in by_scene.items():
            if k < len(v) and len(out) < n:
                out.append(v[orders[s][k]])
        k += 1
    return out


def split_stats(folder: Path, manifest: dict, split: str, max_pairs: int = 400) -> dict:
    pairs = [p for p in manifest["pairs"] if p["split"] == split]
    hist = np.zeros(10)
    step = max(1, len(pairs) // max_pairs)
    for p in pairs[::step]:
        a = exr.read_ao(folder / p["path"] / "ao.exr")
        d = exr.read_depth(folder / p["path"] / "depth.exr")
        hist += np.histogram(a[d > 0], bins=10, range=(0, 1))[0]
    cov = [p["coverage"] for p in pairs]
    dr = np.array([p["depth_range"] for p in pairs]) if pairs else np.zeros((0, 2))
    return {"pairs": len(pairs), "scenes": sorted({p["scene"] for p in pairs}),
            "ao_histogram_10_bins": (hist / max(hist.sum(), 1)).round(4).tolist(),
            "ao_mean": float(np.mean([p["ao_mean"] for p in pairs])) if pairs else None,
            "coverage_mean": float(np.mean(cov)) if cov else None,
            "coverage_min": float(np.min(cov)) if cov else None,
            "depth_min": float(dr[:, 0].min()) if len(dr) else None,
            "depth_max": float(dr[:, 1].max()) if len(dr) else None,
            "radius_range": [min(p["radius"] for p in pairs), max(p["radius"] for p in pairs)]
            if pairs else None}


def preview(folder, out=None, columns: int = 8) -> tuple[Path, dict]:
    folder = Path(folder)
    manifest = load_manifest(folder)
    splits = [s for s in SPLITS if any(p["split"] == s
                                                         for p in manifest["pairs"])]
    cols = []
    for split in splits:
        cols += pick_pairs(manifest, split, columns if split != "val" else max(2, columns // 4))
    tiles = []
    for p in cols:
        d = exr.read_depth(folder / p["path"] / "depth.exr")
        n = exr.read_normal(folder / p["path"] / "normal.exr")
        a = exr.read_ao(folder / p["path"] / "ao.exr")
        tiles.append(np.concatenate([np.repeat(images.depth_to_rgb(d)[..., None], 3, -1),
                                     images.normal_to_rgb(n),
                                     np.repeat(images.to_uint8(a)[..., None], 3, -1)], axis=0))
    gap = np.full((tiles[0].shape[0], 4, 3), 255, np.uint8)
    sheet = np.concatenate([x for t in tiles for x in (t, gap)][:-1], axis=1)
    out = Path(out) if out else folder / "preview.png"
    images.write_png(out, sheet)
    stats = {s: split_stats(folder, manifest, s) for s in splits}
    atomic_write_text(folder / "stats.json", json.dumps(stats, indent=1))
    return out, stats
