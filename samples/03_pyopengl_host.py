"""03 — The same pass in a PyOpenGL/pyrender host, through raw GL texture ids.

pyrender renders the depth buffer in its own (OSMesa) context; the "host" uploads depth and
normals into GL textures with plain PyOpenGL calls; the AO pass wraps the host's current
context and its texture ids, and runs inside it. The AO goes to 03_ao.png.

    python samples/03_pyopengl_host.py [--method gtao] [--size 128]
"""

import argparse
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import numpy as np  # noqa: E402

if not hasattr(np, "infty"):
    np.infty = np.inf  # pyrender 0.1.45 uses the alias numpy 2 removed

import OpenGL  # noqa: E402

OSMESA_PYOPENGL = (3, 1, 10)     # OSMesaCreateContextAttribs; pyrender 0.1.45 pins 3.1.0
if tuple(int(x) for x in OpenGL.__version__.split(".")[:3]) < OSMESA_PYOPENGL:
    raise SystemExit(f"this sample needs PyOpenGL >= 3.1.10 for OSMesa (installed: "
                     f"{OpenGL.__version__}, pinned by pyrender): pip install --no-deps "
                     "PyOpenGL==3.1.10 (install.sh does)")

import pyrender  # noqa: E402
import trimesh  # noqa: E402
from OpenGL import GL  # noqa: E402

from deepao.engine import images  # noqa: E402
from deepao.engine.ao_pass import METHODS, AmbientOcclusion  # noqa: E402
from deepao.engine.context import wrap_current_context  # noqa: E402
from deepao.engine.procedural import default_scene  # noqa: E402
from deepao.engine.pyrender_gbuffer import normals_from_depth  # noqa: E402
from deepao.engine.camera import demo_camera  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
parser.add_argument("--method", default="gtao", choices=METHODS)
parser.add_argument("--size", type=int, default=128)
parser.add_argument("--out", default="03_ao.png")
args = parser.parse_args()

# ---- the host: pyrender + PyOpenGL
scene = default_scene()
camera = demo_camera(scene, args.size)
tri = scene.triangles().reshape(-1, 3)
mesh = trimesh.Trimesh(tri, np.arange(len(tri)).reshape(-1, 3), process=False)
prs = pyrender.Scene()
prs.add(pyrender.Mesh.from_trimesh(mesh, smooth=False))
prs.add(pyrender.PerspectiveCamera(yfov=np.radians(camera.fov_y), znear=camera.near,
                                   zfar=camera.far, aspectRatio=1.0),
        pose=np.linalg.inv(camera.view_matrix()))
renderer = pyrender.OffscreenRenderer(args.size, args.size)    # leaves its context current
depth = renderer.render(prs, flags=pyrender.RenderFlags.DEPTH_ONLY).astype(np.float32)
normal = normals_from_depth(depth, camera)


def host_texture(data, internal, fmt):
    """A texture the way a PyOpenGL host makes one (GL layout: row 0 at the bottom)."""
    tex = GL.glGenTextures(1)
    GL.glBindTexture(GL.GL_TEXTURE_2D, tex)
    GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, internal, args.size, args.size, 0, fmt, GL.GL_FLOAT,
                    np.ascontiguousarray(data[::-1]))
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MIN_FILTER, GL.GL_NEAREST)
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAG_FILTER, GL.GL_NEAREST)
    return int(tex)


depth_id = host_texture(depth, GL.GL_R32F, GL.GL_RED)
normal_id = host_texture(normal, GL.GL_RGB32F, GL.GL_RGB)

# ---- the AO pass inside the host's context, on its raw texture ids
ctx = wrap_current_context("osmesa")
depth_tex = ctx.external_texture(depth_id, (args.size, args.size), 1, 0, "f4")
normal_tex = ctx.external_texture(normal_id, (args.size, args.size), 3, 0, "f4")
ao = AmbientOcclusion(ctx, args.method, radius=0.1 * scene.diagonal)   # auto: GL 3.3 → fragment
out = ao.render(depth_tex, normal_tex, camera)
result = np.frombuffer(out.read(), np.float32).reshape(args.size, args.size)[::-1]
images.write_png(args.out, result)
print(f"wrote {args.out} ({args.method} inside pyrender's {ctx.info['GL_VERSION']} context, "
      f"{ao.passes_last_frame} passes)")
ao.release()
renderer.delete()
