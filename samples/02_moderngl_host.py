"""02 — Drop the AO pass into an existing moderngl renderer.

The "host" here is any moderngl renderer that already has a G-buffer: a linear-depth texture
(R32F, 0 = sky) and a view-space normal texture, in GL layout. Replacing its SSAO pass is
three lines: create the pass once, call render() per frame, sample the returned texture.

    python samples/02_moderngl_host.py [--method deepao|gtao|hbao|ssao|crytek] [--out 02.png]
"""

import argparse

from deepao.engine import images
from deepao.engine.ao_pass import METHODS, AmbientOcclusion
from deepao.engine.composite import Composite
from deepao.engine.context import create_context
from deepao.engine.gbuffer import GBufferRenderer
from deepao.engine.procedural import default_scene
from deepao.engine.camera import demo_camera

parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
parser.add_argument("--method", default="deepao", choices=METHODS)
parser.add_argument("--size", type=int, default=256)
parser.add_argument("--out", default="02_shaded.png")
args = parser.parse_args()

# ---- the host renderer, as it was before DeepAO
ctx = create_context()
scene = default_scene()
camera = demo_camera(scene, args.size)
host_gbuffer = GBufferRenderer(ctx, scene)
shading = Composite(ctx, multibounce=True)

# ---- 1. create the AO pass once (R in world units)
ao_pass = AmbientOcclusion(ctx, args.method, radius=0.1 * scene.diagonal)

for frame in range(3):
    depth_tex, normal_tex = host_gbuffer.draw(camera)          # the host's own G-buffer
    # ---- 2. per frame: AO from the host's textures, in the host's context
    ao_tex = ao_pass.render(depth_tex, normal_tex, camera)
    # ---- 3. the host samples ao_tex where its SSAO texture used to go
    shading.render(ao_tex, depth_tex, normal_tex)

images.write_png(args.out, shading.read())
print(f"wrote {args.out} ({args.method}, {ao_pass.passes_last_frame} AO passes per frame)")
ao_pass.release()
