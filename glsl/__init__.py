"""Hand-written GLSL sources (templates and includes), shipped as package data.

Nothing here runs GL; :mod:`deepao.engine.shader_source` reads these files.
"""

from pathlib import Path

GLSL_DIR = Path(__file__).resolve().parent


def path(name: str) -> Path:
    """Return the path of a shipped GLSL file by name, e.g. ``"gbuffer.glsl"``."""
    p = GLSL_DIR / name
    if not p.is_file():
        raise FileNotFoundError(f"no GLSL source {name!r} in {GLSL_DIR}")
    return p
