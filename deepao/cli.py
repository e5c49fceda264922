"""The ``deepao`` command line, the only one: this file parses arguments and dispatches to the
command bodies (:mod:`deepao.commands`, the benchmarks, the training stage's functions), which
import what they need when they run, so ``deepao --help`` stays cheap (no torch import)."""

from __future__ import annotations

import argparse
import json
import sys

from deepao.engine.ao_settings import METHODS, PRESETS
from deepao.engine.errors import DeepAOError, InputError
from deepao.engine.inference.model_file import SHIPPED
from deepao.engine.optional import missing_extra
from deepao.training.recipes import BUILTIN, SPLITS   # plain data, no torch

PRESET_NAMES = tuple(dict.fromkeys(p for presets in PRESETS.values() for p in presets))


def _add_gbuffer(sub):
    p = sub.add_parser("gbuffer", help="render depth.exr and normal.exr of a scene",
                       description="Render the G-buffer (linear view depth, view-space normals) "
                                   "of SCENE from a camera into DIR/depth.exr and DIR/normal.exr.")
    p.add_argument("scene", help="scene file (OBJ/PLY/STL/OFF/glTF/GLB)")
    p.add_argument("--camera", required=True, help="camera JSON file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--face-normals", action="store_true",
                   help="use face normals even where the asset has authored normals")
    p.set_defaults(func=_cmd_gbuffer)


def _add_tracing(p, seed: bool = True):
    """The ray tracer's options: rays per pixel, and (``seed``) its seed and threads."""
    p.add_argument("--rays", type=int, default=256, help="rays per pixel (default 256)")
    if seed:
        p.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
        p.add_argument("--threads", type=int, default=None,
                       help="tracing threads (default: all)")


def _add_gt(sub):
    p = sub.add_parser("gt", help="ray-traced ground-truth AO plus the G-buffer",
                       description="Render the G-buffer and ray-traced ambient occlusion of SCENE "
                                   "into DIR/depth.exr, normal.exr, ao.exr and ao.png.")
    p.add_argument("scene", help="scene file (OBJ/PLY/STL/OFF/glTF/GLB)")
    p.add_argument("--camera", required=True, help="camera JSON file")
    p.add_argument("--radius", required=True, type=float, help="world-space AO radius R (> 0)")
    _add_tracing(p)
    p.add_argument("--face-normals", action="store_true",
                   help="G-buffer uses face normals even where the asset has authored normals")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=_cmd_gt)


def _add_demo(sub):
    p = sub.add_parser("demo", help="the main job on a built-in default",
                       description=(
                           "Render the built-in procedural room (or --scene): its G-buffer, "
                           f"ray-traced AO and the AO of every method ({', '.join(METHODS)}; "
                           "deepao's high preset too) side "
                           "by side in OUT/demo.png, shaded_*.png, EXRs and demo.json (times, "
                           "SSIM/RMSE vs the ray tracer); --window flies through it instead."))
    p.add_argument("--scene", default=None, help="scene file; default: built-in procedural room")
    p.add_argument("--out", default="deepao_demo", help="output folder (default deepao_demo)")
    p.add_argument("--size", type=int, default=512, help="image width and height (default 512)")
    _add_tracing(p, seed=False)
    p.add_argument("--window", action="store_true",
                   help="open a GLFW window to fly through (keys 1-6 switch methods)")
    p.add_argument("--frames", type=int, default=None,
                   help="window mode: quit after this many frames")
    p.add_argument("--screenshot", default=None, help="window mode: PNG of the last frame")
    p.set_defaults(func=_cmd_demo)


def _add_ao(sub):
    p = sub.add_parser("ao", help="AO of a scene or of your G-buffer by one method",
                       description="AO with METHOD into DIR (ao.exr, ao.png, depth.exr, "
                                   "normal.exr): of SCENE (its G-buffer rendered from --camera), "
                                   "or of a G-buffer folder you have (--gbuffer DIR with "
                                   "depth.exr and normal.exr; the camera from --camera or "
                                   "DIR/camera.json: the passes need its field of view).")
    p.add_argument("scene", nargs="?", default=None,
                   help="scene file (OBJ/PLY/STL/OFF/glTF/GLB); or use --gbuffer")
    p.add_argument("--gbuffer", default=None, metavar="DIR",
                   help="a G-buffer folder (depth.exr, normal.exr) instead of a scene; every "
                        "method but raytrace")
    p.add_argument("--camera", default=None,
                   help="camera JSON file (required with a scene; with --gbuffer, default "
                        "DIR/camera.json)")
    p.add_argument("--radius", required=True, type=float, help="world-space AO radius R")
    p.add_argument("--method", default="deepao", choices=METHODS + ("raytrace",))
    p.add_argument("--preset", default="medium", choices=PRESET_NAMES,
                   help="quality preset: low, medium (default) or high for a classical "
                        "method; medium or high (a richer prior, about 1.6x the frame) for "
                        "deepao")
    p.add_argument("--rays", type=int, default=256, help="rays per pixel for raytrace")
    p.add_argument("--backend", default="auto", choices=("auto", "compute", "fragment"),
                   help="deepao: compute (GL 4.3), fragment (GL 3.1) or auto (default)")
    _add_turns(p, "deepao: ")
    _add_channels(p)
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=_cmd_ao)


def _add_turns(p, prefix=""):
    p.add_argument("--turns", type=int, default=1, choices=(1, 2),
                   help=f"{prefix}2 also runs the network on the view mirrored left to right "
                        "and takes the mean of both (more accurate, the network's cost "
                        "twice); 1 (default): once")


def _cmd_ao(args):
    from deepao import commands
    commands.ao_command(args.scene, args.camera, args.radius, args.method, args.out,
                        args.preset, args.rays, args.backend, gbuffer=args.gbuffer,
                        depth_channel=args.depth_channel,
                        normal_channels=args.normal_channels, turns=args.turns)


def _add_render(sub):
    p = sub.add_parser("render", help="run a scene file's effects (only their passes run)",
                       description="Render one frame of SCENE_FILE (JSON: scene, camera, "
                                   "effects: ao, blur, composite, debug) into DIR and print the "
                                   "passes that ran; effects the file does not name run no "
                                   "pass. Samples: samples/scenes/*.json.")
    p.add_argument("scene_file", help="scene file (JSON, or YAML with PyYAML)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--size", type=int, default=None,
                   help="image side in pixels (default: the file's camera, else 256)")
    p.set_defaults(func=_cmd_render)


def _cmd_render(args):
    from deepao import commands
    commands.render_command(args.scene_file, args.out, args.size)


def _add_infer(sub):
    p = sub.add_parser("infer", help="neural AO for a G-buffer folder",
                       description="Run the DeepAO network on DIR/depth.exr + DIR/normal.exr "
                                   "and write the AO (EXR, with a PNG beside it).")
    p.add_argument("--model", default=None,
                   help="model: .deepao (any backend) or a PyTorch .pt/run folder (torch, or "
                        "frozen on the fly); default: the shipped model")
    _add_deepao_preset(p)
    p.add_argument("--gbuffer", required=True, help="folder with depth.exr and normal.exr")
    p.add_argument("--radius", required=True, type=float, help="world-space AO radius R (> 0)")
    p.add_argument("--camera", default=None,
                   help="camera JSON (its size must match); its focal length scales the radius "
                        "the network gets to the model's training images (without it: R as "
                        "given); required for a model with a classical AO prior (the shipped "
                        "one), whose prior pass needs the field of view")
    p.add_argument("--backend", default="auto", choices=("torch", "compute", "fragment", "auto"),
                   help="torch (CPU reference), compute (GL 4.3), fragment (GL 3.1) or auto: "
                        "compute where GL >= 4.3, else fragment (default)")
    p.add_argument("--fp16", action="store_true", help="store GLSL intermediates as RGBA16F")
    _add_turns(p)
    _add_channels(p)
    p.add_argument("--out", required=True, help="output ao.exr")
    p.set_defaults(func=_cmd_infer)


def _add_channels(p):
    p.add_argument("--depth-channel", default=None, metavar="NAME",
                   help="depth.exr channel (default: Z, else the only channel, else one "
                        "named like depth; a file with several asks for this)")
    p.add_argument("--normal-channels", default=None, metavar="A,B,C",
                   help="normal.exr channels (default: R,G,B, X,Y,Z or N.x,N.y,N.z, whichever "
                        "the file has)")


def _add_deepao_preset(p):
    p.add_argument("--preset", default="medium", choices=tuple(SHIPPED),
                   help="which shipped model without --model: medium (default) or high (a "
                        "richer classical prior, about 1.6x the frame)")


def _no_preset_beside_model(args):
    """--model, or the shipped model of --preset: not both."""
    if args.model is not None and args.preset != "medium":
        raise InputError(f"--preset {args.preset} picks a shipped model; with --model, leave "
                         "it out")


def _shipped_or(args):
    """--model, or the shipped model of --preset (not both)."""
    from deepao.commands import load_frozen
    _no_preset_beside_model(args)
    return load_frozen(args.model, args.preset)


def _add_pack(sub):
    p = sub.add_parser("pack", help="write a self-contained shader pack for any GL host",
                       description="Write DIR/pack.json, one GLSL file per pass and "
                                   "weights.bin: everything a C/C++ host needs to run the net "
                                   "(a prior model's classical prior passes included: the host "
                                   "gives depth, normals, R and the camera's field of view).")
    p.add_argument("--model", default=None, help=".deepao or .pt model (default: shipped)")
    _add_deepao_preset(p)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--target", default="compute", choices=("compute", "fragment"))
    p.add_argument("--fp16", action="store_true", help="RGBA16F intermediates")
    p.add_argument("--unfused", action="store_true", help="one pass per op (debugging)")
    p.add_argument("--weights", default="literal", choices=("literal", "ubo"),
                   help="literal: weights as constants in the shader code (default, faster; "
                        "weights.bin stays empty); ubo: uniform blocks read from weights.bin")
    p.add_argument("--store", default="image", choices=("image", "buffer"),
                   help="compute outputs: image (imageStore; default, for GPUs) or buffer "
                        "(storage buffers the host copies into the textures; faster on "
                        "llvmpipe)")
    p.add_argument("--kernel", default="auto",
                   help="compute 3x3 convs: auto (default: lerp for compute and literal "
                        "weights, else direct), direct, lerp (direct, upsampled inputs "
                        "interpolated in the shader from unfiltered texels), tile "
                        "(shared-memory input tiles) or winograd (Winograd F(2x2, 3x3)); "
                        "all but direct need compute and literal weights")
    p.add_argument("--reads", default="texture", choices=("texture", "image"),
                   help="compute passes read tensors as texture (texelFetch and the "
                        "bilinear filter; default, for GPUs) or image (the unfiltered reads as "
                        "imageLoad from read-only image units 8 and up; faster on llvmpipe)")
    p.set_defaults(func=_cmd_pack)


def _cmd_pack(args):
    from deepao.engine.inference.pack import build_pack, save_pack
    if args.store == "buffer" and args.target != "compute":
        raise InputError("--store buffer needs --target compute (fragment passes write "
                         "render targets)")
    from deepao.engine.inference.codegen import check_kernel, check_reads
    check_kernel(args.kernel, args.target, args.weights, arg="--kernel")
    check_reads(args.reads, args.target, arg="--reads",
                needs="--target compute (fragment passes sample)")
    pack = build_pack(_shipped_or(args), args.target, not args.unfused, args.fp16,
                      weights=args.weights, store=args.store, kernel=args.kernel,
                      reads=args.reads)
    f = save_pack(pack, args.out)
    n_classical = sum(p.classical for p in pack.passes)
    extra = f" (+ {n_classical} classical prior passes)" if n_classical else ""
    print(f"wrote {f}: {len(pack.passes) - n_classical} {args.target} network passes{extra}, "
          f"{f'{len(pack.blob)} weight bytes' if pack.blob else 'weights in the shader code'}")


def _add_export(sub):
    p = sub.add_parser("export", help="freeze a trained model into a .deepao file",
                       description="Fold BatchNorm (float64), pack the weights in vec4 order and "
                                   "write the versioned .deepao file the GLSL runtime reads.")
    p.add_argument("model", help="run folder (uses best.pt) or a model/checkpoint .pt file")
    p.add_argument("--out", required=True, help="output .deepao file")
    p.set_defaults(func=_cmd_export)


def _add_calibrate(sub):
    p = sub.add_parser("calibrate", help="fit the classical baselines to the ray-traced GT",
                       description="Grid-search radius scale and power of every classical "
                                   "method and preset (GTAO's and VBAO's with the presets' "
                                   "tap spread, recorded) against a dataset's ray-traced "
                                   "training pairs; writes engine/calibration.json (or --out).")
    p.add_argument("--data", required=True, help="dataset folder (as `deepao dataset build`)")
    p.add_argument("--pairs", type=int, default=36,
                   help="training pairs, spread over the scenes (default 36)")
    p.add_argument("--methods", nargs="+", default=None, help="subset of gtao hbao ssao crytek vbao")
    p.add_argument("--out", default=None, help="calibration file (default: the package's)")
    p.set_defaults(func=_cmd_calibrate)


def _cmd_calibrate(args):
    from deepao.engine.ao_pass import CALIBRATION_FILE
    from deepao.calibrate import calibrate, format_calibration
    if args.pairs < 1:
        raise InputError(f"--pairs must be >= 1, got {args.pairs}")
    r = calibrate(args.data, args.pairs, args.out or CALIBRATION_FILE, args.methods)
    print(format_calibration(r))


def _add_bench(sub):
    p = sub.add_parser("bench", help="benchmarks (print what they measured, and where)",
                       description="Benchmarks. They print their measurements and the GL "
                                   "renderer; llvmpipe is a CPU rasteriser, not a GPU.")
    bsub = p.add_subparsers(dest="bench_command", metavar="WHAT")
    bsub.required = True
    g = bsub.add_parser("gt", help="ground-truth tracer throughput (rays/s, peak memory)")
    g.add_argument("--scene", default=None, help="scene file (default: built-in room)")
    g.add_argument("--size", type=int, default=512)
    g.add_argument("--rays", type=int, default=256)
    g.add_argument("--repeats", type=int, default=3)
    g.set_defaults(func=_cmd_bench_gt)
    i = bsub.add_parser("inference", help="GLSL and torch inference speed and memory")
    i.add_argument("--model", default=None, help="model (default: the shipped one)")
    i.add_argument("--res", nargs="*", default=None, help="sizes as WxH (default: 512x512 "
                   "1280x720 1920x1080)")
    i.add_argument("--repeats", type=int, default=5)
    i.add_argument("--out", default=None, help="also write the results as JSON")
    i.add_argument("--gpu-model", action="store_true",
                   help="print the GPU cost model instead (per pass FLOPs, bytes, arithmetic "
                        "intensity, roofline ms on stated GPUs; at the first --res, default "
                        "1920x1080); runs nothing")
    i.set_defaults(func=_cmd_bench_inference)
    f = bsub.add_parser("fma", help="the GL renderer's fp32 FMA ceiling beside the CPU's peak",
                        description="Time a compute shader of FMAs alone (glsl/bench_fma.glsl: "
                                    "8 vec4 fma chains an invocation, one store): the most "
                                    "GFLOP/s any kernel can reach on this renderer; on "
                                    "llvmpipe set LP_NUM_THREADS as for the other benches.")
    f.add_argument("--invocations", type=int, default=65536)
    f.add_argument("--iterations", type=int, default=4096)
    f.add_argument("--repeats", type=int, default=5)
    f.set_defaults(func=_cmd_bench_fma)
    a = bsub.add_parser("accuracy", help="accuracy vs time of every method (needs torch)",
                        description="Every AO method at several settings on the same G-buffers "
                                    "against the ray-traced GT; writes report.md, pareto.png, "
                                    "ratios.json, accuracy.json, grid.png and figure.png to OUT.")
    a.add_argument("--data", required=True, help="dataset folder")
    a.add_argument("--split", default="val", choices=SPLITS,
                   help="val: the validation scenes; test: a generalisation set such as the "
                        "`sponza` recipe")
    a.add_argument("--out", required=True, help="report folder")
    a.add_argument("--model", default=None, help="deepao model (default: the shipped one)")
    a.add_argument("--quick", action="store_true", help="few views and settings (for CI)")
    a.add_argument("--max-pairs", type=int, default=None,
                   help="at most this many views, the same number from each scene")
    a.add_argument("--variants", nargs="*", default=(),
                   help="more deepao models (other widths): each adds a compute fp32 point")
    a.add_argument("--rays", nargs="*", type=int, default=None,
                   help="ray counts of the ray-traced rows (default 8 32 128 1024; 8 64 with "
                        "--quick); --rays alone: none (about half a run's time)")
    a.set_defaults(func=_cmd_bench_accuracy)
    v = bsub.add_parser("variants", help="the table of networks tried, from bench accuracy "
                        "reports",
                        description="One row per network (the shipped model and each "
                                    "--variants file) of the given `bench accuracy` report "
                                    "folders: parameters, MAC/pixel, and per report its GLSL "
                                    "ms and SSIM / RMSE; prints it, or writes it to --out.")
    v.add_argument("reports", nargs="+", help="bench accuracy output folders (accuracy.json)")
    v.add_argument("--out", default=None, help="markdown file to write")
    v.set_defaults(func=_cmd_bench_variants)
    f = bsub.add_parser("footprint", help="network accuracy against the image's focal length "
                        "in pixels, with and without the radius compensation (needs torch)",
                        description="Re-renders views of a dataset at narrower FOVs (r × the "
                                    "training focal length in pixels: r = 2 is 512² from a 256² "
                                    "recipe) and scores the network given R·r^e for several "
                                    "exponents e, beside GTAO/HBAO medium; writes report.md, "
                                    "footprint.json and footprint.png to OUT.")
    f.add_argument("--data", required=True, help="dataset folder")
    f.add_argument("--split", default="val", choices=SPLITS)
    f.add_argument("--out", required=True, help="report folder")
    f.add_argument("--model", default=None, help="PyTorch model (default: the shipped one)")
    f.add_argument("--views", type=int, default=8, help="views, spread over the scenes")
    f.add_argument("--rays", type=int, default=4096, help="GT rays per pixel")
    f.add_argument("--ratios", type=float, nargs="+", default=None,
                   help="focal length ratios r (default: 1 2 4.2)")
    f.add_argument("--exponents", type=float, nargs="+", default=None,
                   help="exponents e (default: 0 0.25 0.5 0.75 1)")
    f.set_defaults(func=_cmd_bench_footprint)


def _parse_res(values):
    out = []
    for v in values:
        try:
            w, h = (int(x) for x in v.lower().split("x"))
        except ValueError:
            raise InputError(f"--res {v!r}: expected WIDTHxHEIGHT, e.g. 512x512") from None
        out.append((w, h))
    return out


def _cmd_bench_gt(args):
    import json
    from deepao.bench import bench_gt
    r = bench_gt(args.scene, args.size, args.rays, args.repeats)
    print(json.dumps(r, indent=1))
    print(f"{r['rays_per_second'] / 1e6:.1f} M rays/s end to end ({r['size']}², {r['rays']} "
          f"rays, {r['threads']} threads, {r['seconds']:.2f} s, peak RSS "
          f"{r['peak_rss_mib']:.0f} MiB)")


def _cmd_bench_fma(args):
    from deepao.bench import bench_fma, format_fma
    print(format_fma(bench_fma(args.invocations, args.iterations, args.repeats)))


def _cmd_bench_inference(args):
    from deepao.bench import RESOLUTIONS, bench_inference, format_inference
    if args.gpu_model:
        from pathlib import Path
        from deepao.commands import load_frozen
        from deepao.engine.inference.model_file import installed
        from deepao.gpu_model import format_gpu_model
        w, h = _parse_res(args.res)[0] if args.res else (1920, 1080)
        if args.model is None:        # the shipped model, and the high preset's beside it
            name = "deepao (shipped)"
            more = (("deepao high (shipped)", load_frozen(None, "high")),) \
                if installed("high") else ()
        else:                         # another model is named by its file, not "shipped"
            name, more = f"deepao ({Path(args.model).name})", ()
        print(format_gpu_model(load_frozen(args.model), w, h, name, more))
        return
    res = _parse_res(args.res) if args.res else RESOLUTIONS
    r = bench_inference(args.model, res, repeats=args.repeats, out=args.out)
    print(format_inference(r))


def _cmd_bench_accuracy(args):
    from pathlib import Path
    from deepao.bench_accuracy import bench_accuracy
    bench_accuracy(args.data, args.out, args.split, args.quick, args.model,
                   max_pairs=args.max_pairs, variants=args.variants, rays=args.rays)
    print((Path(args.out) / "report.md").read_text())


def _cmd_bench_variants(args):
    from deepao.bench_accuracy import variant_table
    from deepao.engine.atomic import atomic_write_text
    table = variant_table(args.reports)
    if args.out:
        atomic_write_text(args.out, table)
    print(table, end="")


def _cmd_bench_footprint(args):
    from pathlib import Path
    from deepao.bench_footprint import EXPONENTS, RATIOS, bench_footprint
    bench_footprint(args.data, args.out, args.split, args.model, args.ratios or RATIOS,
                    args.exponents or EXPONENTS, args.views, args.rays)
    print((Path(args.out) / "report.md").read_text())


def _cmd_infer(args):
    from deepao import commands
    _no_preset_beside_model(args)
    commands.infer_command(args.model, args.gbuffer, args.radius, args.camera, args.backend,
                           args.fp16, args.out, args.depth_channel, args.normal_channels,
                           args.preset, turns=args.turns)


def _cmd_export(args):
    from deepao import commands
    commands.export_command(args.model, args.out)


def _cmd_gbuffer(args):
    from deepao import commands
    commands.gbuffer_command(args.scene, args.camera, args.out, args.face_normals)


def _cmd_gt(args):
    from deepao import commands
    commands.gt_command(args.scene, args.camera, args.radius, args.rays, args.seed, args.out,
                     args.face_normals, args.threads)


def _cmd_demo(args):
    from deepao import commands
    if args.window:
        commands.window_command(args.scene, args.size, args.frames, args.screenshot)
    else:
        commands.demo_command(args.scene, args.out, args.size, args.rays)


def _add_training(sub) -> None:
    """``dataset``, ``train`` and ``eval`` (the training stage; torch is imported by their
    bodies only)."""
    ds = sub.add_parser("dataset", help="build and inspect datasets",
                        description="Build datasets of depth/normal/AO triples, or preview one.")
    dsub = ds.add_subparsers(dest="dataset_command", metavar="ACTION")
    dsub.required = True
    b = dsub.add_parser("build", help="build (or resume) a dataset from a recipe",
                        description="Build a dataset from a recipe; resumable: run the same "
                                    "command again to continue a killed build.")
    b.add_argument("--recipe", required=True, help=" | ".join(BUILTIN) + " | recipe.json")
    b.add_argument("--out", required=True, help="output folder")
    b.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    b.add_argument("--threads", type=int, default=None,
                   help="tracing threads per worker (default: cores / workers)")
    b.add_argument("--engine", choices=("local", "dask"), default="local",
                   help="local process pool (default) or a Dask cluster")
    b.add_argument("--assets", default=None,
                   help="assets folder (default $DEEPAO_ASSETS or ../shared/assets)")
    b.add_argument("--shards", type=int, default=None,
                   help="build at most this many missing shards, then stop")
    b.set_defaults(func=_cmd_build, command="dataset build")
    p = dsub.add_parser("preview", help="contact sheet PNG and per-split statistics",
                        description="Write DIR/preview.png (depth, normal, AO rows) and "
                                    "DIR/stats.json, and print the statistics.")
    p.add_argument("folder", help="dataset folder")
    p.add_argument("--out", default=None, help="PNG path (default DIR/preview.png)")
    p.set_defaults(func=_cmd_preview, command="dataset preview")
    c = dsub.add_parser("card", help="a dataset card: per scene kind, pairs, AO histogram, "
                                     "preview (Markdown + PNGs)",
                        description="Write a Markdown dataset card with a labelled preview "
                                    "sheet and per-scene AO histograms beside it.")
    c.add_argument("folder", help="dataset folder (complete: with manifest.json)")
    c.add_argument("--out", required=True, help="Markdown path, e.g. docs/dataset_real.md")
    c.add_argument("--per-scene", type=int, default=24,
                   help="views per scene read for its histogram (default 24)")
    c.set_defaults(func=_cmd_card, command="dataset card")


    t = sub.add_parser("train", help="train the DeepAO network on a dataset",
                       description="Train on DIR's training scenes, validate on its validation "
                                   "scenes; checkpoints, metrics.csv and curve.png go to RUN.")
    t.add_argument("--data", required=True, help="dataset folder (with manifest.json)")
    t.add_argument("--out", required=True, help="run folder")
    t.add_argument("--config", default=None,
                   help="TrainConfig JSON (model: network widths, prior (a classical AO "
                        "input, e.g. {\"method\": \"gtao\", \"preset\": \"low\"}); lr, "
                        "lr_schedule, l1_weight, l2_weight, init (a model to fine-tune, or a "
                        "narrower one to widen), ...)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out")
    t.add_argument("--epochs", type=int, default=None, help="override the config's epochs")
    t.add_argument("--max-minutes", type=float, default=None,
                   help="stop (resumably, after an epoch) once training has taken this long")
    t.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"),
                   help="auto (default): CUDA when torch sees a GPU, else the CPU. Under "
                        "`torchrun --nproc_per_node N` the N processes train data-parallel "
                        "(gloo on the CPU, NCCL on CUDA)")
    t.set_defaults(func=_cmd_train, command="train")
    e = sub.add_parser("eval", help="evaluate a model on a dataset split",
                       description="SSIM/RMSE/MAE/PSNR per scene and overall, beside the "
                                   "GT-vs-GT ceiling (and, with --visible-pairs, the "
                                   "visible-geometry ceiling; with --depth-buffer-pairs, "
                                   "the depth-buffer reference); writes OUT/eval.json and "
                                   "OUT/eval.png.")
    e.add_argument("--model", default=None, help="model file (default: the shipped model)")
    _add_deepao_preset(e)
    e.add_argument("--data", required=True, help="dataset folder")
    e.add_argument("--split", default="val", choices=SPLITS,
                   help="val: validation scenes; test: a generalisation set (recipe sponza)")
    e.add_argument("--out", default=None, help="report folder (default: DATA/eval)")
    _add_turns(e)
    e.add_argument("--ceiling-pairs", type=int, default=8,
                   help="views re-rendered for the GT-vs-GT ceiling (0 = skip)")
    e.add_argument("--visible-pairs", type=int, default=0,
                   help="views traced again against only the triangles they show, for the "
                        "visible-geometry ceiling: what knowing every visible surface but "
                        "nothing hidden could reach (0 = skip, the default)")
    e.add_argument("--depth-buffer-pairs", type=int, default=0,
                   help="views traced again against only the surface their depth buffer "
                        "holds (neighbouring pixels joined unless their depths differ by "
                        "more than 10 %%), for the depth-buffer reference: what a "
                        "screen-space method that read the buffer exactly, with every ray, "
                        "would reach (0 = skip, the default)")
    e.add_argument("--assets", default=None, help="assets folder for re-rendering")
    e.add_argument("--baselines", action="store_true",
                   help="also evaluate the calibrated GTAO/HBAO/SSAO/Crytek on the same pairs")
    e.set_defaults(func=_cmd_eval, command="eval")




def _cmd_train(args):
    from deepao.training.train import TrainConfig, train

    from pathlib import Path

    cfg = TrainConfig.load(args.config) if args.config else None
    if cfg is None and (args.epochs is not None or args.max_minutes is not None):
        # an override on its own: of the run's own config when resuming, else the default
        saved = Path(args.out) / "config.json"
        cfg = TrainConfig.load(saved) if args.resume and saved.is_file() else TrainConfig()
    if args.epochs is not None:
        cfg.epochs = args.epochs
    if args.max_minutes is not None:
        cfg.max_minutes = args.max_minutes
    r = train(args.data, args.out, cfg, resume=args.resume, device=args.device)
    if r["rank"] == 0:                  # under torchrun: one summary, from rank 0
        print(json.dumps(r, indent=1))


def _cmd_eval(args):
    from pathlib import Path

    from deepao.training.evaluate import evaluate, format_table
    from deepao.training.infer import shipped_model_path
    from deepao.training.model import load_model

    _no_preset_beside_model(args)
    model = load_model(args.model or shipped_model_path(args.preset))
    out = args.out or str(Path(args.data) / "eval")
    r = evaluate(model, args.data, args.split, out, args.ceiling_pairs, args.assets,
                 visible_pairs=args.visible_pairs, depth_buffer_pairs=args.depth_buffer_pairs,
                 turns=args.turns)
    if args.baselines:
        from deepao.training.evaluate import evaluate_baselines
        r["baselines"] = evaluate_baselines(args.data, args.split)
    from deepao.training.evaluate import write_report
    write_report(r, out)
    print(format_table(r))
    print(f"wrote {out}/eval.json and {out}/eval.png")


def _cmd_build(args):
    from deepao.training.dataset import build
    from deepao.training.recipes import load_recipe

    recipe = load_recipe(args.recipe)
    s = build(recipe, args.out, workers=args.workers, engine=args.engine, assets=args.assets,
              threads=args.threads, shard_limit=args.shards)
    print(f"dataset {recipe.name}: {s['shards_done']}/{s['shards_total']} shards, "
          f"{s['pairs_total']} pairs in {args.out}; this run built {s['pairs_built']} pairs in "
          f"{s['seconds']:.1f} s = {s['pairs_per_hour']:.0f} pairs/hour, "
          f"{s['rays_per_second'] / 1e6:.1f} M rays/s")
    if "manifest" not in s:
        print("incomplete: run the same command again to continue")


def _cmd_card(args):
    from deepao.training.card import card

    print(f"wrote {card(args.folder, args.out, args.per_scene)}")


def _cmd_preview(args):
    from deepao.training.preview import preview

    out, stats = preview(args.folder, args.out)
    print(f"wrote {out}")
    print(json.dumps(stats, indent=1))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="deepao", description="DeepAO-GL: neural screen-space ambient occlusion for OpenGL.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in (_add_demo, _add_gbuffer, _add_gt, _add_ao, _add_render, _add_infer, _add_export,
                _add_pack, _add_calibrate, _add_bench, _add_training):
        add(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except DeepAOError as exc:
        print(f"deepao {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:      # an extra the command needs is not installed
        advice = missing_extra(exc)
        if advice is None:
            raise
        print(f"deepao {args.command}: error: {advice}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
