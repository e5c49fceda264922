"""The bodies of the ``deepao`` commands (``gbuffer``, ``gt``, ``demo``, ``ao``, ``infer``,
``export``, the window), apart from argument parsing (:mod:`deepao.cli`) so they can be called
from Python and tested directly.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from deepao.engine.ao_settings import check_turns
from deepao.engine.atomic import atomic_write_text
from deepao.engine import exr, images
from deepao.engine.camera import Camera, demo_camera
from deepao.engine.context import create_context, info
from deepao.engine.errors import InputError
from deepao.engine.footprint import net_radius, network_view
from deepao.engine.groundtruth import GroundTruthRenderer
from deepao.engine.inference.model_file import load_frozen as engine_load_frozen
from deepao.engine.inference.model_file import pick_backend
from deepao.engine.gbuffer import render_gbuffer
from deepao.engine.optional import require
from deepao.engine.scene import load_scene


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
    tqdm = require("tqdm", "progress bars").tqdm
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


def demo_methods() -> tuple:
    """What the demo compares: every method at its default settings, and deepao's high preset
    beside its default ("deepao high")."""
    from deepao.engine.ao_pass import METHODS
    return METHODS[:1] + ("deepao high",) + METHODS[1:]


def compare_methods(ctx, gtr, camera, radius, rays, out: Path, prefix: str = "",
                    methods=None, quiet=False) -> dict:
    """Every AO method (:func:`demo_methods`; ``"method preset"`` names a preset) and the ray
    tracer on one view; writes ``{prefix}demo.png`` (ray traced | methods...),
    ``{prefix}shaded_*.png`` and EXRs; returns times and metrics."""
    from deepao.engine.ao_pass import AmbientOcclusion
    from deepao.engine.composite import Composite
    from deepao.engine.metrics import image_metrics

    size = (camera.width, camera.height)
    t0 = time.perf_counter()
    gt = gtr.render(camera, radius, rays, 0) if quiet else \
        _trace_with_progress(gtr, camera, radius, rays, 0)
    t_gt = time.perf_counter() - t0
    if not prefix:
        write_gbuffer(out, gt.gbuffer.depth, gt.gbuffer.normal)
    exr.write_ao(out / f"{prefix}ao_raytrace.exr", gt.ao)
    results = {"raytrace": {"ms": t_gt * 1e3, "note": f"{rays} rays, CPU Embree"}}
    tiles = [("raytrace", gt.ao, [f"ray traced ({rays} rays)", f"{t_gt * 1e3:.0f} ms (CPU)"])]
    depth_tex, normal_tex = gtr.gbuffer.draw(camera)    # host-style GL-layout textures
    shade = Composite(ctx)
    for method in methods or demo_methods():
        name, _, preset = method.partition(" ")
        try:
            pas = AmbientOcclusion(ctx, name, radius=radius, **({"preset": preset} if preset
                                                                 else {}))
        except InputError as exc:  # e.g. the shipped model missing in a source checkout
            print(f"  {method}: skipped ({exc})")
            continue
        pas.render(depth_tex, normal_tex, camera)           # warm-up (compiles shaders)
        ctx.finish()
        t0 = time.perf_counter()
        tex = pas.render(depth_tex, normal_tex, camera)
        ctx.finish()
        ms = (time.perf_counter() - t0) * 1e3
        ao = np.frombuffer(tex.read(), np.float32).reshape(size[1], size[0])[::-1].copy()
        shade.render(tex, depth_tex, normal_tex)
        stem = method.replace(" ", "_")
        images.write_png(out / f"{prefix}shaded_{stem}.png", shade.read())
        exr.write_ao(out / f"{prefix}ao_{stem}.exr", ao)
        m = image_metrics(ao, gt.ao)
        results[method] = {"ms": ms, "passes": pas.passes_last_frame, **m}
        tiles.append((method, ao, [method, f"SSIM {m['ssim']:.3f}", f"{ms:.1f} ms (GL)"]))
        pas.release()
    shade.release()
    scale = max(1, 256 // max(size[1], 1))          # small views: labels stay readable
    sheet = np.concatenate([images.label(a, text, scale) for _, a, text in tiles], axis=1)
    images.write_png(out / f"{prefix}demo.png", sheet)
    results["_columns"] = [k for k, _, _ in tiles]
    return results


def format_results(results: dict) -> str:
    lines = ["| method | ms (wall) | passes | SSIM vs ray traced | RMSE |", "|---|---|---|---|---|"]
    for k, r in results.items():
        if k.startswith("_"):
            continue
        if "ssim" not in r:     # the reference itself
            lines.append(f"| {k} ({r.get('note', 'reference')}) | {r['ms']:.1f} | | reference | |")
            continue
        lines.append(f"| {k} | {r['ms']:.1f} | {r.get('passes', '')} | "
                     f"{r['ssim']:.4f} | {r['rmse']:.4f} |")
    return "\n".join(lines)


def _check_demo_args(size, rays=1, frames=None) -> None:
    """InputError naming the demo's argument at fault, before anything runs or is written."""
    from deepao.engine.camera import check_pixels
    check_pixels(size, "--size")
    if rays < 1:
        raise InputError(f"--rays must be >= 1, got {rays}")
    if frames is not None and frames < 1:
        raise InputError(f"--frames must be >= 1, got {frames}")


def demo_command(scene_path, out, size=512, rays=256) -> None:
    """The main job on a built-in default: the procedural room (or a scene file) rendered with
    every AO method beside the ray-traced ground truth; PNG/EXR outputs and a timing table."""
    from deepao.engine.groundtruth import default_radius
    from deepao.engine.procedural import default_scene

    _check_demo_args(size, rays)

    scene = load_scene(scene_path) if scene_path else default_scene()
    camera = demo_camera(scene, size)
    radius = default_radius(scene, 0.1) if scene_path is None else default_radius(scene)
    out = _out_dir(out)
    ctx = create_context()
    print(f"renderer: {info(ctx)}")
    print(f"scene: {scene.name} ({scene.n_triangles} triangles), {size}x{size}, R={radius:.3g}")
    gtr = GroundTruthRenderer(ctx, scene)
    results = compare_methods(ctx, gtr, camera, radius, rays, out)
    gtr.release()
    camera.save(out / "camera.json")
    ao = exr.read_ao(out / "ao_raytrace.exr")
    images.write_png(out / "ao.png", ao)
    atomic_write_text(out / "demo.json", json.dumps({"renderer": str(info(ctx)), "radius": radius,
                                               "size": size, "results": results}, indent=1))
    print(format_results(results))
    print(f"wrote {out}/demo.png ({' | '.join(results['_columns'])}), shaded_*.png, EXRs, "
          "demo.json")

def window_command(scene_path, size, frames=None, screenshot=None) -> None:
    from deepao.engine.groundtruth import default_radius
    from deepao.engine.procedural import default_scene
    from deepao.window import run_window

    _check_demo_args(size, frames=frames)
    scene = load_scene(scene_path) if scene_path else default_scene()
    camera = demo_camera(scene, size)
    radius = default_radius(scene, 0.1) if scene_path is None else default_radius(scene)
    r = run_window(scene, camera, radius, frames, screenshot)
    print(f"window closed after {r['frames']} frames ({r['renderer']})"
          + (f"; screenshot {screenshot}" if screenshot else ""))


def load_frozen(model_path, preset: str = "medium"):
    """A FrozenModel from a .deepao file (None: the shipped one of deepao quality ``preset``),
    or frozen on the fly from a PyTorch model (this layer may import the exporter; the engine
    reads .deepao only)."""
    if model_path is None or Path(model_path).suffix == ".deepao":
        return engine_load_frozen(model_path, preset)
    p = Path(model_path)
    try:
        from deepao.model_export.export import frozen_from_torch
    except ImportError as exc:
        raise InputError(f"--model {p}: a PyTorch model needs torch installed; export it with "
                         "`deepao export` first") from exc
    return frozen_from_torch(p)


def infer_command(model_path, gbuffer, radius, camera, backend, fp16, out,
                  depth_channel=None, normal_channels=None, preset="medium",
                  turns=1) -> None:
    """``deepao infer``: the network's AO of a G-buffer folder into OUT (EXR and PNG), on
    torch or a GLSL backend; ``turns`` 2 also runs it on the view mirrored left to right and
    writes the mean of both (``AOSettings.turns``)."""
    check_turns(turns)
    depth, normal = exr.read_gbuffer(gbuffer, depth_channel, normal_channels)
    if not radius > 0:
        raise InputError(f"--radius must be > 0, got {radius}")
    cam = None
    if camera:
        cam = Camera.load(camera)
        if (cam.height, cam.width) != depth.shape:
            raise InputError(f"--camera {camera}: {cam.width}x{cam.height} does not match the "
                             f"G-buffer's {depth.shape[1]}x{depth.shape[0]}")

    def prior_of(spec, ctx=None):
        """The classical AO a prior model takes (None for others); it needs the camera."""
        if spec is None:
            return None
        from deepao.engine.prior import describe
        from deepao.engine.prior_pass import PriorRenderer
        if cam is None:
            raise InputError(f"--camera is required: this model takes a classical AO prior "
                             f"({describe(spec)}), which needs the field of view")
        pr = PriorRenderer(spec, ctx)
        try:
            return pr.render(depth, normal, cam, radius)
        finally:
            pr.release()

    if backend == "torch":
        if fp16:
            raise InputError("--fp16 applies to the GLSL backends only")
        try:
            from deepao.training.infer import run_torch, shipped_model_path
            from deepao.training.model import load_model
        except ImportError as exc:
            raise InputError("--backend torch needs torch installed (the train extra)") from exc
        from deepao.model_export.export import resolve_model_file
        model = load_model(resolve_model_file(model_path) if model_path else
                           shipped_model_path(preset))
        trained = model.train_focal_px
        focal, offset = network_view(cam, depth, trained)
        ao = run_torch(model, depth, normal, radius, focal, prior=prior_of(model.cfg.prior),
                       depth_offset=offset, turns=turns)
        used = "torch (CPU)"
    else:
        from deepao.engine.inference.runtime import NeuralAO

        frozen = load_frozen(model_path, preset)
        ctx = create_context(require=430 if backend == "compute" else 330)
        chosen = pick_backend(ctx, backend)
        prior = prior_of(frozen.graph.prior_spec, ctx)
        nao = NeuralAO(ctx, frozen, chosen, fused=True, fp16=fp16)
        trained = frozen.train_focal_px
        focal, offset = network_view(cam, depth, trained)
        ao = nao.run_arrays(depth, normal, radius, focal, prior=prior, depth_offset=offset,
                            turns=turns)
        nao.release()
        used = f"{chosen}{' fp16' if fp16 else ''} on {info(ctx)}"
    out = Path(out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True)
    exr.write_ao(out, ao)
    images.write_png(out.with_suffix(".png"), ao)
    print(f"wrote {out} and {out.with_suffix('.png')} ({depth.shape[1]}x{depth.shape[0]}, "
          f"backend {used}{', 2 turns' if turns == 2 else ''})")
    if cam is not None and cam.orthographic:
        print(f"orthographic camera: the network got R as given and its depths shifted by "
              f"{offset:.6g} (see deepao.engine.footprint)")
    elif trained and focal is None:
        print(f"note: no --camera, so the network got R as given; it was trained on images "
              f"of focal length {trained:.1f} px, and for others the camera lets it scale R "
              "(see deepao.engine.footprint)")
    elif trained:
        print(f"radius for the network: {net_radius(radius, focal, trained):.6g} (R {radius:g}, "
              f"focal length {focal:.1f} px, trained at {trained:.1f} px)")


def ao_command(scene_path, camera_path, radius, method, out, preset="medium", rays=256,
               backend="auto", gbuffer=None, depth_channel=None, normal_channels=None,
               turns=1) -> None:
    """``deepao ao``: AO by one method (or ray traced) into OUT, of SCENE (its G-buffer
    rendered from the camera) or of a user's G-buffer folder. ``turns`` (deepao): 2 also
    runs the network on the mirror image, the mean of both."""
    from deepao.engine.ao_pass import METHODS, AmbientOcclusion

    if turns != 1 and method != "deepao":
        raise InputError(f"--turns {turns}: applies to --method deepao only, not {method}")

    if method not in METHODS + ("raytrace",):
        raise InputError(f"--method {method!r}: expected one of "
                         f"{', '.join(METHODS + ('raytrace',))}")
    if not radius > 0:
        raise InputError(f"--radius must be > 0, got {radius}")
    if (scene_path is None) == (gbuffer is None):
        raise InputError("give either SCENE or --gbuffer DIR (not both, not neither)")
    if gbuffer is not None:
        if method == "raytrace":
            raise InputError("--method raytrace needs the scene's geometry: pass SCENE, not "
                             "--gbuffer")
        depth, normal = exr.read_gbuffer(gbuffer, depth_channel, normal_channels)
        cam_file = Path(camera_path) if camera_path else Path(gbuffer) / "camera.json"
        if not cam_file.is_file():
            raise InputError(f"--camera: {cam_file} does not exist; the AO passes need the "
                             "G-buffer's camera (its field of view): pass --camera CAM.json")
        camera = Camera.load(cam_file)
        if (camera.height, camera.width) != depth.shape:
            raise InputError(f"--camera {cam_file}: {camera.width}x{camera.height} does not "
                             f"match the G-buffer's {depth.shape[1]}x{depth.shape[0]}")
        out = _out_dir(out)
        ctx = create_context()
        kw = {"backend": backend, "turns": turns} if method == "deepao" else {}
        pas = AmbientOcclusion(ctx, method, radius=radius, preset=preset, **kw)
        ao = pas.render_arrays(depth, normal, camera)
        pas.release()
        exr.write_ao(out / "ao.exr", ao)
        images.write_png(out / "ao.png", ao)
        print(f"wrote {out}/ao.exr, ao.png (method {method}, R={radius:g}, G-buffer {gbuffer}; "
              f"renderer: {info(ctx)})")
        return
    if camera_path is None:
        raise InputError("--camera is required with a scene")
    scene = load_scene(scene_path)
    camera = Camera.load(camera_path)
    out = _out_dir(out)
    ctx = create_context()
    if method == "raytrace":
        gtr = GroundTruthRenderer(ctx, scene)
        gt = _trace_with_progress(gtr, camera, radius, rays, 0)
        gtr.release()
        depth, normal, ao = gt.gbuffer.depth, gt.gbuffer.normal, gt.ao
    else:
        gb = render_gbuffer(ctx, scene, camera)
        depth, normal = gb.depth, gb.normal
        kw = {"backend": backend, "turns": turns} if method == "deepao" else {}
        pas = AmbientOcclusion(ctx, method, radius=radius, preset=preset, **kw)
        ao = pas.render_arrays(depth, normal, camera)
        pas.release()
    write_gbuffer(out, depth, normal)
    exr.write_ao(out / "ao.exr", ao)
    images.write_png(out / "ao.png", ao)
    print(f"wrote {out}/ao.exr, ao.png, depth.exr, normal.exr (method {method}, R={radius:g}; "
          f"renderer: {info(ctx)})")


def export_command(model, out) -> None:
    from deepao.engine import format as fmt
    from deepao.model_export.export import frozen_from_torch

    frozen = frozen_from_torch(model)
    fmt.save(out, frozen)
    n = sum(op.weight_vec4s for op in frozen.graph.ops)
    print(f"wrote {out}: format v{fmt.FORMAT_VERSION}, {len(frozen.graph.ops)} ops, "
          f"{n * 16} weight bytes ({len(frozen.weights) * 16} with UBO alignment)")


def render_command(scene_file, out, size=None) -> list:
    """``deepao render``: one frame of a scene file's effects (:mod:`deepao.engine.pipeline`)
    into OUT — ao.exr/ao.png for an AO effect, shaded.png for a composite, debug_<view>.png for
    debug views — and the list of passes that ran (printed)."""
    from deepao.engine.pipeline import Pipeline, load_scene_file

    spec = load_scene_file(scene_file)
    ctx = create_context()
    pipe = Pipeline(ctx, spec, size=size)      # checks the size before OUT is made
    out = _out_dir(out)
    try:
        tex = pipe.frame()
        w, h = tex["depth"].size

        def rows(t, comps=1):                       # GL layout → row 0 at the top
            a = np.frombuffer(t.read(), np.float32).reshape(h, w, -1)[::-1, :, :comps]
            return a[..., 0].copy() if comps == 1 else a.copy()

        written = []
        if "ao" in tex:
            ao = rows(tex["ao"])
            exr.write_ao(out / "ao.exr", ao)
            images.write_png(out / "ao.png", ao)
            written += ["ao.exr", "ao.png"]
        if "shaded" in tex:
            images.write_png(out / "shaded.png", pipe.composite.read())
            written.append("shaded.png")
        for view in pipe.debug:
            if view == "ao" and "ao" not in tex:
                continue
            img = {"ao": lambda: rows(tex["ao"]),
                   "depth": lambda: images.depth_to_rgb(rows(tex["depth"])),
                   "normal": lambda: images.normal_to_rgb(rows(tex["normal"], 3))}[view]()
            images.write_png(out / f"debug_{view}.png", images.label(img, [view]))
            written.append(f"debug_{view}.png")
        ran = list(pipe.ran)
    finally:
        pipe.release()
    print(f"passes that ran: {', '.join(f'{n} ({k})' for n, k in ran)} = "
          f"{sum(k for _, k in ran)} (renderer: {info(ctx)})")
    print(f"wrote {', '.join(str(out / f) for f in written) or 'nothing (no output effect)'}")
    return ran
