"""01 — Render a G-buffer and AO headless.

Builds the procedural room, renders its G-buffer, runs the shipped DeepAO model (generated
GLSL) and the ray-traced ground truth, and writes them side by side to 01_ao.png.

    python samples/01_gbuffer_and_ao.py [--size 256] [--out 01_ao.png]
"""

import argparse

import numpy as np

from deepao.engine import images
from deepao.engine.ao_pass import AmbientOcclusion
from deepao.engine.context import create_context, info
from deepao.engine.groundtruth import GroundTruthRenderer
from deepao.engine.procedural import default_scene
from deepao.engine.camera import demo_camera

parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
parser.add_argument("--size", type=int, default=256)
parser.add_argument("--rays", type=int, default=256)
parser.add_argument("--out", default="01_ao.png")
args = parser.parse_args()

ctx = create_context()                       # EGL, else OSMesa; DEEPAO_GL forces one
print("renderer:", info(ctx))
scene = default_scene()
camera = demo_camera(scene, args.size)
radius = 0.1 * scene.diagonal                # world-space AO radius

gt_renderer = GroundTruthRenderer(ctx, scene)
gt = gt_renderer.render(camera, radius, rays=args.rays)   # G-buffer + ray-traced AO

ao = AmbientOcclusion(ctx, "deepao", radius=radius)       # the shipped model
neural = ao.render_arrays(gt.gbuffer.depth, gt.gbuffer.normal, camera)

images.write_png(args.out, np.concatenate([neural, gt.ao], axis=1))
print(f"wrote {args.out}: DeepAO (left) | ray traced, {args.rays} rays (right)")
