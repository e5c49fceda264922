"""Reads ``glsl/*.glsl`` files into compilable shader sources and caches programs.

As moderngl-window's ``ShaderSource``: a source must start with ``#version``; ``#define``s are
injected right after it (the stage's ``VERTEX_SHADER``/``FRAGMENT_SHADER``/``COMPUTE_SHADER`` and
any caller defines); ``#include "name.glsl"`` is resolved recursively with a depth limit; and
``#line`` directives keep compiler messages pointing at the right file and line (GLSL names files
by number, so :class:`ShaderError` translates the numbers back to names).

``DEEPAO_DUMP_SHADERS=DIR`` writes every final source to DIR for debugging.

This module assembles text and compiles it; it does not decide what a shader computes.
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path

from .atomic import atomic_write_text
from .errors import ShaderError

GLSL_DIR = Path(__file__).resolve().parent.parent / "glsl"
MAX_INCLUDE_DEPTH = 16
STAGES = ("VERTEX_SHADER", "FRAGMENT_SHADER", "COMPUTE_SHADER")
_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$')
_VERSION = re.compile(r"^\s*#\s*version\s+\d+")


def glsl_dir() -> Path:
    try:
        from deepao.glsl import GLSL_DIR as installed
        return installed
    except ImportError:  # running from a source tree without install
        return GLSL_DIR


@dataclass(frozen=True)
class Source:
    text: str
    files: tuple  # index → file name, for #line translation

    def explain(self, log: str) -> str:
        """Rewrite ``0(12)``/``0:12`` style locations in a driver log to ``file.glsl:12``."""
        def sub(m):
            idx, line = int(m.group(2)), m.group(3)
            name = self.files[idx] if idx < len(self.files) else f"<source {idx}>"
            return f"{m.group(1)}{name}:{line}"
        # Mesa writes "0:12(5): error", NVIDIA "0(12) : error"; only rewrite at a word start.
        return re.sub(r"(?m)(^|\s)(\d+)[(:](\d+)\)?", sub, log)


def _format_define(name: str, value) -> str:
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise ShaderError(f"bad #define name {name!r}")
    if value is None or value is True:
        return f"#define {name}"
    if isinstance(value, float):
        return f"#define {name} {value!r}"
    return f"#define {name} {value}"


def load_source(name: str, stage: str | None = None, defines: dict | None = None,
                text: str | None = None, search_dir: Path | None = None) -> Source:
    """Assemble one shader stage from ``glsl/NAME`` (or from ``text`` given as that file).

    Args:
        name: file name under the GLSL folder, used for messages when ``text`` is given.
        stage: one of STAGES, defined after ``#version``; None for a single-stage file.
        defines: extra ``#define``s (name → value; True/None for a bare define).
        text: source text to use instead of reading the file (generated shaders).
        search_dir: where ``#include`` looks (defaults to the GLSL folder).
    """
    root = Path(search_dir) if search_dir else glsl_dir()
    files: list[str] = []

    def file_id(n):
        if n not in files:
            files.append(n)
        return files.index(n)

    def read(n):
        p = root / n
        if not p.is_file():
            raise ShaderError(f"GLSL file {n!r} not found in {root}")
        return p.read_text()

    def expand(n, body, depth, stack):
        if depth > MAX_INCLUDE_DEPTH:
            raise ShaderError(f"#include nested deeper than {MAX_INCLUDE_DEPTH} at {n!r} "
                              f"(chain: {' -> '.join(stack)})")
        fid = file_id(n)
        out = []
        for lineno, line in enumerate(body.splitlines(), 1):
            m = _INCLUDE.match(line)
            if m:
                inc = m.group(1)
                if inc in stack:
                    raise ShaderError(f"circular #include of {inc!r} in {n}:{lineno} "
                                      f"(chain: {' -> '.join(stack + [inc])})")
                out.append(f"#line 1 {file_id(inc)}")
                out.append(expand(inc, read(inc), depth + 1, stack + [inc]))
                out.append(f"#line {lineno + 1} {fid}")
            elif _VERSION.match(line):
                if depth > 0:
                    raise ShaderError(f"{n}:{lineno}: #version in an included file")
                out.append(line)
            else:
                out.append(line)
        return "\n".join(out)

    body = text if text is not None else read(name)
    lines = body.splitlines()
    first = next((i for i, l in enumerate(lines) if l.strip() and not l.strip().startswith("//")),
                 None)
    if first is None or not _VERSION.match(lines[first]):
        raise ShaderError(f"{name}: a GLSL source must begin with #version")
    if stage is not None and stage not in STAGES:
        raise ShaderError(f"unknown shader stage {stage!r}; expected one of {STAGES}")
    head = [lines[first]]
    if stage:
        head.append(f"#define {stage}")
    for k, v in sorted((defines or {}).items()):
        head.append(_format_define(k, v))
    fid = file_id(name)
    head.append(f"#line {first + 2} {fid}")
    rest = "\n".join(lines[first + 1:])
    expanded = expand(name, rest, 0, [name])
    src = "\n".join(head) + "\n" + expanded + "\n"
    _dump(name, stage, src)
    return Source(src, tuple(files))


def _dump(name, stage, src):
    folder = os.environ.get("DEEPAO_DUMP_SHADERS")
    if not folder:
        return
    Path(folder).mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha1(src.encode()).hexdigest()[:10]
    suffix = {"VERTEX_SHADER": "vert", "FRAGMENT_SHADER": "frag", "COMPUTE_SHADER": "comp"}.get(
        stage, "glsl")
    atomic_write_text(Path(folder) / f"{Path(name).stem}.{digest}.{suffix}", src)


_PROGRAMS: dict = {}


def _compile(ctx, name, fn, sources):
    try:
        return fn()
    except Exception as exc:  # moderngl raises plain Exception with the driver log
        msg = str(exc)
        for s in sources:
            msg = s.explain(msg)
        raise ShaderError(f"{name}: GLSL compile/link failed:\n{msg}") from None


def program(ctx, name: str, defines: dict | None = None, text: str | None = None):
    """A cached render program from a multi-stage file (vertex + fragment)."""
    key = (id(ctx), "render", name, tuple(sorted((defines or {}).items())), text)
    prog = _PROGRAMS.get(key)
    if prog is None or prog.ctx is not ctx:
        vs = load_source(name, "VERTEX_SHADER", defines, text)
        fs = load_source(name, "FRAGMENT_SHADER", defines, text)
        prog = _compile(ctx, name, lambda: ctx.program(vertex_shader=vs.text,
                                                       fragment_shader=fs.text), (vs, fs))
        _PROGRAMS[key] = prog
    return prog


def compute(ctx, name: str, defines: dict | None = None, text: str | None = None):
    """A cached compute shader."""
    key = (id(ctx), "compute", name, tuple(sorted((defines or {}).items())), text)
    prog = _PROGRAMS.get(key)
    if prog is None or prog.ctx is not ctx:
        cs = load_source(name, "COMPUTE_SHADER", defines, text)
        prog = _compile(ctx, name, lambda: ctx.compute_shader(cs.text), (cs,))
        _PROGRAMS[key] = prog
    return prog


def forget(ctx) -> None:
    """Drop cached programs of ``ctx`` (call before releasing it)."""
    for k in [k for k in _PROGRAMS if k[0] == id(ctx)]:
        _PROGRAMS.pop(k).release()
