"""``deepao dataset card``: a dataset card for people — per scene its split, kind, source
file, pairs, radius range, AO mean and histogram, and a preview — as Markdown plus two PNGs
(``<name>_previews.png``: one AO | normal tile per scene, labelled; ``<name>_histograms.png``:
each scene's AO histogram over its geometry pixels).

Pairs per hour come from the build's own records (``build_seconds_total``, the sum of the
shards' wall times over all workers, and the last run's wall clock).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from deepao.engine import exr, images
from deepao.engine.atomic import atomic_target, atomic_write_text
from deepao.engine.camera import Camera

from .dataset import load_manifest

BINS = 10


def footprint_px(pair: dict, depth: np.ndarray) -> float:
    """A view's AO radius R in pixels at its median geometry depth: how far, on screen, the
    occluders that count lie (what a network's receptive field has to reach without a prior:
    :func:`deepao.training.model.receptive_radius`)."""
    cam = Camera.of_pair(pair)
    if cam.orthographic:
        return pair["radius"] / cam.pixel_size
    return cam.focal_px * pair["radius"] / float(np.median(depth[depth > 0]))


def _scene_rows(folder: Path, manifest: dict, per_scene: int):
    recipe = {s["name"]: s for s in manifest["recipe"]["scenes"]}
    by_scene = {}
    for p in manifest["pairs"]:
        by_scene.setdefault(p["scene"], []).append(p)
    rows = []
    for name, pairs in by_scene.items():
        step = max(1, len(pairs) // per_scene)
        hist = np.zeros(BINS)
        r_px = []
        for p in pairs[::step]:
            a = exr.read_ao(folder / p["path"] / "ao.exr")
            d = exr.read_depth(folder / p["path"] / "depth.exr")
            hist += np.histogram(a[d > 0], bins=BINS, range=(0, 1))[0]
            if (d > 0).any():
                r_px.append(footprint_px(p, d))
        e = recipe.get(name, {})
        rows.append({"scene": name, "split": pairs[0]["split"], "kind": e.get("kind", "?"),
                     "assets": e.get("assets", []), "pairs": len(pairs),
                     "cameras": len({p["camera"] for p in pairs}),
                     "radius": [min(p["radius"] for p in pairs), max(p["radius"] for p in pairs)],
                     "fov": [min(p["view"]["fov_y"] for p in pairs),
                             max(p["view"]["fov_y"] for p in pairs)],
                     "ao_mean": float(np.mean([p["ao_mean"] for p in pairs])),
                     "coverage": float(np.mean([p["coverage"] for p in pairs])),
                     "hist": hist / max(hist.sum(), 1), "preview": pairs[len(pairs) // 2],
                     "r_px": np.percentile(r_px, [10, 50, 90]) if r_px else None})
    order = {"train": 0, "val": 1, "test": 2}
    rows.sort(key=lambda r: (order.get(r["split"], 3), r["kind"], r["scene"]))
    return rows


def _preview_sheet(folder: Path, rows: list, path: Path, columns: int = 6) -> None:
    from PIL import Image, ImageDraw

    tiles = []
    for r in rows:
        base = folder / r["preview"]["path"]
        a = images.to_uint8(exr.read_ao(base / "ao.exr"))
        n = images.normal_to_rgb(exr.read_normal(base / "normal.exr"))
        t = Image.fromarray(np.concatenate([np.repeat(a[..., None], 3, -1), n], axis=1))
        t = t.resize((256, 128))
        draw = ImageDraw.Draw(t)
        label = f"{r['scene']} ({r['split']}, {r['kind']})"
        draw.rectangle((0, 0, 7 * len(label) + 6, 13), fill=(0, 0, 0))
        draw.text((3, 1), label, fill=(255, 255, 255))
        tiles.append(t)
    rows_n = (len(tiles) + columns - 1) // columns
    sheet = Image.new("RGB", (columns * 256, rows_n * 128), (255, 255, 255))
    for i, t in enumerate(tiles):
        sheet.paste(t, ((i % columns) * 256, (i // columns) * 128))
    with atomic_target(path) as tmp:
        sheet.save(tmp, format="PNG")


def _histograms(rows: list, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 6
    n_rows = (len(rows) + cols - 1) // cols
    fig, axes = plt.subplots(n_rows, cols, figsize=(2.2 * cols, 1.6 * n_rows), squeeze=False)
    edges = np.linspace(0, 1, BINS + 1)
    for ax, r in zip(axes.flat, rows):
        ax.bar(edges[:-1], r["hist"], width=1 / BINS, align="edge",
               color="C1" if r["split"] == "val" else "C0")
        ax.set_title(f"{r['scene']} ({r['split']})", fontsize=7)
        ax.set_xlim(0, 1)
        ax.set_yscale("log")
        ax.set_ylim(1e-4, 1)
        ax.tick_params(labelsize=6)
    for ax in list(axes.flat)[len(rows):]:
        ax.axis("off")
    fig.supxlabel("AO (geometry pixels)", fontsize=8)
    fig.supylabel("fraction of pixels (log)", fontsize=8)
    fig.tight_layout()
    with atomic_target(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def card(folder, out, per_scene: int = 24) -> Path:
    """Write the card ``out`` (.md) and its two PNGs beside it; return the Markdown path."""
    folder, out = Path(folder), Path(out)
    m = load_manifest(folder)
    rows = _scene_rows(folder, m, per_scene)
    out.parent.mkdir(parents=True, exist_ok=True)
    prev, hist = out.with_name(out.stem + "_previews.png"), out.with_name(out.stem + "_histograms.png")
    _preview_sheet(folder, rows, prev)
    _histograms(rows, hist)
    rec = m["recipe"]
    n = {s: sum(r["pairs"] for r in rows if r["split"] == s) for s in ("train", "val", "test")}
    procedural = sum(r["pairs"] for r in rows if r["split"] == "train" and not r["assets"])
    secs = m.get("build_seconds_total", 0.0)
    last = m.get("last_run", {})
    lines = [f"# Dataset card: `{rec['name']}`", "",
             f"Built with `deepao dataset build --recipe {rec['name']}`: "
             f"{rec['resolution']}² pairs (depth, normal, ray-traced AO), rotations "
             f"{rec['rotations']}, training GT at {rec['rays_train']} rays, validation GT at "
             f"{rec['rays_val']} rays, field of view "
             + (f"{rec['fov_range'][0]:.0f}–{rec['fov_range'][1]:.0f}° drawn per camera"
                if rec.get("fov_range") else f"{rec['fov_y']}°") + ".", "",
             f"- training pairs: **{n['train']}** from "
             f"{sum(r['split'] == 'train' for r in rows)} scenes "
             f"({procedural} procedural = {procedural / max(n['train'], 1):.1%}); "
             f"validation pairs: **{n['val']}** from {sum(r['split'] == 'val' for r in rows)} "
             "scenes" + (f"; test pairs: {n['test']}" if n["test"] else ""),
             f"- build time: {secs / 3600:.2f} h of shard work in total"
             + (f"; the last run: {last.get('seconds', 0) / 3600:.2f} h wall with "
                f"{last.get('workers')} workers, {last.get('pairs_per_hour', 0):.0f} pairs/hour "
                f"({last.get('pairs_built')} pairs built in that run)" if last else ""),
             "", f"![previews: AO | normal of one view per scene]({prev.name})", "",
             f"![AO histograms per scene]({hist.name})", "",
             "| scene | split | kind | source | pairs | cameras | R (world units) | "
             "R in pixels (10 / 50 / 90 %) | FOV ° | AO mean | coverage | "
             "AO histogram (10 bins, 0→1, %) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        h = " ".join(f"{100 * v:.0f}" for v in r["hist"])
        src = ", ".join(f"`{a}`" for a in r["assets"]) or "procedural"
        lines.append(f"| {r['scene']} | {r['split']} | {r['kind']} | {src} | {r['pairs']} | "
                     f"{r['cameras']} | {r['radius'][0]:.3g}–{r['radius'][1]:.3g} | "
                     + (" / ".join(f"{v:.0f}" for v in r["r_px"]) if r["r_px"] is not None
                        else "—") + " | "
                     f"{r['fov'][0]:.0f}–{r['fov'][1]:.0f} | {r['ao_mean']:.3f} | "
                     f"{r['coverage']:.2f} | {h} |")
    lines += ["", "R in pixels: per sampled view, R × the focal length in pixels / the median "
              "geometry depth (R / the pixel size for an orthographic view); the 10th, 50th "
              "and 90th percentile over a scene's sampled views.",
              "", "Sources and licenses of the real scenes: `../shared/assets/README.md` "
              "(keep the credits with any published image of them)."]
    atomic_write_text(out, "\n".join(lines) + "\n")
    return out
