"""Sponza demo: a camera path through Crytek Sponza (McGuire's cleaned version, metres) with
every AO method beside the ray-traced ground truth, headless.

Sponza comes from ``$DEEPAO_ASSETS`` or ``../shared/assets`` (or a path argument); when it is
absent a built-in procedural atrium stands in. Sponza is a generalisation test: the shipped
model never saw it. Writes per-frame ``frame_NN_demo.png`` (ray traced | deepao | gtao | hbao |
ssao | crytek), ``frame_NN_shaded_*.png`` and ``timing.md``.

    python samples/sponza/sponza_demo.py [SPONZA.obj] [--frames 4] [--size 256] [--out sponza_out]
    xvfb-run -a python samples/sponza/sponza_demo.py --window      # interactive
"""

import argparse
import json
from pathlib import Path

import numpy as np

from deepao.engine.assets import assets_dir
from deepao.engine.camera import Camera
from deepao.engine.context import create_context, info
from deepao.engine.groundtruth import GroundTruthRenderer
from deepao.engine.procedural import SceneSpec, generate
from deepao.engine.scene import load_scene
from deepao.commands import compare_methods, format_results

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("scene", nargs="?", default=None, help="Sponza OBJ (default: from assets)")
parser.add_argument("--frames", type=int, default=4)
parser.add_argument("--size", type=int, default=256)
parser.add_argument("--rays", type=int, default=256)
parser.add_argument("--out", default="sponza_out")
parser.add_argument("--window", action="store_true",
                    help="fly through in a GLFW window instead (1-5 switch methods, Esc quits)")
parser.add_argument("--frames-window", type=int, default=None, help=argparse.SUPPRESS)
parser.add_argument("--screenshot", default=None, help="window mode: PNG of the last frame")
args = parser.parse_args()

path = Path(args.scene) if args.scene else None
if path is None:
    root = assets_dir(required=False)
    cand = root / "sponza" / "sponza_mcguire.obj" if root else None
    path = cand if cand and cand.is_file() else None
if path is not None:
    scene = load_scene(path)
    radius = 0.5                                       # metres
    lo, hi = scene.bounds()
    y = lo[1] + 0.15 * (hi - lo)[1]
    eyes = [(x, y, 0.0) for x in np.linspace(lo[0] * 0.7, hi[0] * 0.35, args.frames)]
    look = [(e[0] + 6.0, y - 0.4, 0.6 * np.sin(i)) for i, e in enumerate(eyes)]   # down the nave
else:
    print("Sponza not found: using the built-in procedural atrium")
    scene = generate(SceneSpec("atrium", 7))
    radius = 0.5
    lo, hi = scene.bounds()
    eyes = [(0.0, 2.0, z) for z in np.linspace(lo[2] * 0.6, hi[2] * 0.6, args.frames)]
    look = [(2.0 * np.sin(i), 1.2, e[2] + 5.0) for i, e in enumerate(eyes)]

if args.window:
    from deepao.window import run_window
    cam = Camera(eye=tuple(eyes[0]), target=tuple(look[0]), width=args.size, height=args.size,
                 near=0.01, far=1000)
    r = run_window(scene, cam, radius, args.frames_window, args.screenshot)
    print(f"window closed after {r['frames']} frames ({r['renderer']})")
    raise SystemExit(0)

out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)
ctx = create_context()
print(f"renderer: {info(ctx)}; scene {scene.name}: {scene.n_triangles} triangles, R={radius}")
gtr = GroundTruthRenderer(ctx, scene)
table, summary = [], {}
for i, (e, t) in enumerate(zip(eyes, look)):
    cam = Camera(eye=tuple(e), target=tuple(t), width=args.size, height=args.size,
                 near=0.01, far=1000)
    r = compare_methods(ctx, gtr, cam, radius, args.rays, out, prefix=f"frame_{i:02d}_",
                        quiet=True)
    summary[f"frame_{i:02d}"] = r
    table.append(f"## frame {i:02d}\n\n" + format_results(r))
    print(f"frame {i}: " + ", ".join(f"{k} {v['ms']:.0f} ms" for k, v in r.items()
                                      if not k.startswith("_")))
gtr.release()
(out / "timing.md").write_text(f"renderer: {info(ctx)}\n\n" + "\n\n".join(table) + "\n")
(out / "timing.json").write_text(json.dumps(summary, indent=1))
print(f"wrote {out}/frame_*_demo.png, shaded PNGs, timing.md")
