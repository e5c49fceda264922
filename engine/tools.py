"""Implementations of the engine's CLI commands (``gbuffer``, ``gt``, ``demo``).

Kept apart from argument parsing so they can be called from Python and tested directly.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from . import exr, images
from .camera import Camera
from .context import create_context, info
from .errors import InputError
from .groundtruth import GroundTruthRenderer
from .gbuffer import render_gbuffer
from .scene import load_scene


def _out_dir(path) -> Path:
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_gbuffer(out: Path, depth, normal) -> None:
    exr.write_depth(out / "depth.exr", depth)
    exr.write_normal(out / "normal.exr", normal)


def gbuffer_command(scene_path, camera_path, out, face_normals=False) -> None:
    scene = load_scene(scene_path)
    camera = Camera.load(camera_path)
    out = _out_dir(out)
    ctx = create_context()
    gb = render_gbuffer(ctx, scene, camera, face_normals)
    write_gbuffer(out, gb.depth, gb.normal)
    print(f"wrote {out}/depth.exr, normal.exr  ({camera.width}x{camera.height}, "
          f"coverage {gb.mask.mean():.1%}, renderer: {info(ctx)})")


def _trace_with_progress(gt: GroundTruthRenderer, camera, radius, rays, seed):
    total = int(rays) * camera.width * camera.height
    with tqdm(total=total, unit="ray", unit_scale=True, desc="tracing AO", leave=False) as bar:
        return gt.render(camera, radius, rays, seed, progress=bar.update)


def gt_command(scene_path, camera_path, radius, rays, seed, out, face_normals=False,
               threads=None) -> None:
    if not radius > 0:
        raise InputError(f"--radius must be > 0, got {radius}")
    if rays < 1:
        raise InputError(f"--rays must be >= 1, got {rays}")
    scene = load_scene(scene_path)
    camera = Camera.load(camera_path)
    out = _out_dir(out)
    ctx = create_context()
    gtr = GroundTruthRenderer(ctx, scene, face_normals, threads)
    t0 = time.perf_counter()
    gt = _trace_with_progress(gtr, camera, radius, rays, seed)
    dt = time.perf_counter() - t0
    gtr.release()
    write_gbuffer(out, gt.gbuffer.depth, gt.gbuffer.normal)
    exr.write_ao(out / "ao.exr", gt.ao)
    images.write_png(out / "ao.png", gt.ao)
    st = gtr.tracer.stats
    print(f"wrote {out}/depth.exr, normal.exr, ao.exr, ao.png  (R={radius:g}, {rays} rays, "
          f"seed {seed}; {st.rays / 1e6:.1f} M rays in {dt:.2f} s = "
          f"{st.rays / max(dt, 1e-9) / 1e6:.1f} M rays/s end to end)")


def demo_camera(scene, size: int) -> Camera:
    lo, hi = scene.bounds()
    ext = hi - lo
    eye = lo + ext * np.array([0.2, 0.42, 0.82])
    target = lo + ext * np.array([0.62, 0.12, 0.3])
    return Camera(eye=tuple(eye), target=tuple(target), width=size, height=size,
                  near=0.01 * float(np.linalg.norm(ext)) / 10, far=10 * float(np.linalg.norm(ext)))


def demo_command(scene_path, out, size=512, rays=256) -> None:
    """Render the built-in procedural room (or a scene file): G-buffer + GT AO to EXR/PNG."""
    from .groundtruth import default_radius
    from .procedural import default_scene

    scene = load_scene(scene_path) if scene_path else default_scene()
    camera = demo_camera(scene, size)
    radius = default_radius(scene, 0.1) if scene_path is None else default_radius(scene)
    out = _out_dir(out)
    ctx = create_context()
    print(f"renderer: {info(ctx)}")
    print(f"scene: {scene.name} ({scene.n_triangles} triangles), {size}x{size}, R={radius:.3g}, "
          f"{rays} rays/pixel")
    gtr = GroundTruthRenderer(ctx, scene)
    t0 = time.perf_counter()
    gt = _trace_with_progress(gtr, camera, radius, rays, 0)
    dt = time.perf_counter() - t0
    gtr.release()
    write_gbuffer(out, gt.gbuffer.depth, gt.gbuffer.normal)
    exr.write_ao(out / "ao.exr", gt.ao)
    camera.save(out / "camera.json")
    sheet = np.concatenate([
        np.repeat(images.depth_to_rgb(gt.gbuffer.depth)[..., None], 3, -1),
        images.normal_to_rgb(gt.gbuffer.normal),
        np.repeat(images.to_uint8(gt.ao)[..., None], 3, -1)], axis=1)
    images.write_png(out / "ao.png", gt.ao)
    images.write_png(out / "demo.png", sheet)
    st = gtr.tracer.stats
    (out / "demo.json").write_text(json.dumps({
        "scene": scene.info or scene.name, "radius": radius, "rays": rays,
        "renderer": str(info(ctx)), "seconds": dt, "rays_per_second": st.rays / max(dt, 1e-9)},
        indent=1))
    print(f"wrote {out}/demo.png (depth | normal | ray-traced AO), ao.png and EXRs in {dt:.1f} s "
          f"({st.rays / max(dt, 1e-9) / 1e6:.1f} M rays/s)")
