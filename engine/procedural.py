"""Procedural scenes: deterministic for a seed, each records how it was made.

Kinds (``KINDS``): ``room`` (furnished room), ``corridor`` (long hall with columns and doors),
``atrium`` (arcades of arches on columns, galleries), ``stairs`` (flights with rails and landings),
``terrain`` (height field with rocks, poles and leaf-like planes), ``clutter`` (stacked and
interpenetrating primitives resting on each other). Every scene is multiplied by a random global
scale (log-uniform over ``scale_range``), so the dataset covers widely varying scales.

Only geometry is produced here (as :class:`deepao.engine.scene.Scene`); cameras live in the
dataset builder.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .optional import require
from .scene import PROCEDURAL_KINDS as KINDS
from .scene import Mesh, Scene

trimesh = require("trimesh", "procedural scenes")


@dataclass
class SceneSpec:
    kind: str
    seed: int
    scale: float = 1.0
    detail: float = 1.0   # multiplies object counts

    def to_dict(self) -> dict:
        return asdict(self)


class _Builder:
    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.parts: list[tuple[str, trimesh.Trimesh]] = []

    def add(self, name, mesh, translate=(0, 0, 0), rotate_y=0.0, rotate=None):
        m = mesh.copy()
        if rotate is not None:
            m.apply_transform(rotate)
        if rotate_y:
            m.apply_transform(trimesh.transformations.rotation_matrix(rotate_y, (0, 1, 0)))
        m.apply_translation(translate)
        self.parts.append((name, m))
        return m

    def box(self, name, size, centre, rotate_y=0.0):
        return self.add(name, trimesh.creation.box(size), centre, rotate_y)

    def cylinder(self, name, radius, height, base, sections=24, axis="y"):
        m = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
        # trimesh cylinders are along Z, centred: stand them up along +Y from `base`.
        if axis == "y":
            m.apply_transform(trimesh.transformations.rotation_matrix(-math.pi / 2, (1, 0, 0)))
            m.apply_translation((0, height / 2, 0))
        return self.add(name, m, base)

    # --------------------------------------------------------------- composite elements
    def shell(self, w, d, h, ceiling=True, thickness=0.1):
        t = thickness
        self.box("floor", (w + 2 * t, t, d + 2 * t), (0, -t / 2, 0))
        if ceiling:
            self.box("ceiling", (w + 2 * t, t, d + 2 * t), (0, h + t / 2, 0))
        self.box("wall_n", (w, h, t), (0, h / 2, -d / 2 - t / 2))
        self.box("wall_s", (w, h, t), (0, h / 2, d / 2 + t / 2))
        self.box("wall_w", (t, h, d), (-w / 2 - t / 2, h / 2, 0))
        self.box("wall_e", (t, h, d), (w / 2 + t / 2, h / 2, 0))

    def table(self, x, z, rot):
        r = self.rng
        w, d, h = r.uniform(0.8, 2.2), r.uniform(0.6, 1.2), r.uniform(0.65, 0.8)
        top = 0.04
        c, s = math.cos(rot), math.sin(rot)
        self.box("table_top", (w, top, d), (x, h - top / 2, z), rot)
        for sx in (-1, 1):
            for sz in (-1, 1):
                lx, lz = sx * (w / 2 - 0.06), sz * (d / 2 - 0.06)
                self.box("table_leg", (0.05, h - top, 0.05),
                         (x + c * lx + s * lz, (h - top) / 2, z - s * lx + c * lz), rot)
        # things resting on the table
        for _ in range(r.integers(0, 4)):
            self.rest_object(x + r.uniform(-w / 3, w / 3), h, z + r.uniform(-d / 3, d / 3), 0.15)

    def chair(self, x, z, rot):
        r = self.rng
        s_ = r.uniform(0.4, 0.5)
        h = r.uniform(0.42, 0.48)
        c, s = math.cos(rot), math.sin(rot)
        self.box("chair_seat", (s_, 0.04, s_), (x, h, z), rot)
        bx, bz = 0.0, -s_ / 2
        self.box("chair_back", (s_, r.uniform(0.4, 0.6), 0.03),
                 (x + c * bx + s * bz, h + 0.25, z - s * bx + c * bz), rot)
        for sx in (-1, 1):
            for sz in (-1, 1):
                lx, lz = sx * (s_ / 2 - 0.03), sz * (s_ / 2 - 0.03)
                self.box("chair_leg", (0.03, h, 0.03),
                         (x + c * lx + s * lz, h / 2, z - s * lx + c * lz), rot)

    def shelf(self, x, z, rot, h=None):
        r = self.rng
        w, d = r.uniform(0.8, 1.6), r.uniform(0.3, 0.45)
        h = h or r.uniform(1.4, 2.2)
        n = int(r.integers(3, 6))
        c, s = math.cos(rot), math.sin(rot)
        for sx in (-1, 1):
            lx = sx * w / 2
            self.box("shelf_side", (0.03, h, d), (x + c * lx, h / 2, z - s * lx), rot)
        for i in range(n):
            y = 0.05 + i * (h - 0.1) / (n - 1)
            self.box("shelf_board", (w, 0.025, d), (x, y, z), rot)
            for _ in range(r.integers(0, 4)):
                u = r.uniform(-w / 2.5, w / 2.5)
                self.rest_object(x + c * u, y + 0.0125, z - s * u, 0.08)

    def rest_object(self, x, y, z, size):
        """A primitive resting on the plane at height y (touching it)."""
        r = self.rng
        k = r.integers(0, 5)
        s = size * r.uniform(0.5, 1.5)
        if k == 0:
            self.box("obj_box", (s, s * r.uniform(0.5, 2), s), (x, y + s * 0.5, z), r.uniform(0, 6.3))
        elif k == 1:
            m = trimesh.creation.icosphere(subdivisions=2, radius=s / 2)
            self.add("obj_sphere", m, (x, y + s / 2, z))
        elif k == 2:
            self.cylinder("obj_cyl", s / 2, s * r.uniform(0.5, 2.5), (x, y, z), sections=16)
        elif k == 3:
            m = trimesh.creation.cone(radius=s / 2, height=s * 1.5, sections=16)
            m.apply_transform(trimesh.transformations.rotation_matrix(-math.pi / 2, (1, 0, 0)))
            self.add("obj_cone", m, (x, y, z))
        else:
            m = trimesh.creation.torus(major_radius=s / 2, minor_radius=s / 6,
                                       major_sections=24, minor_sections=10)
            m.apply_transform(trimesh.transformations.rotation_matrix(-math.pi / 2, (1, 0, 0)))
            self.add("obj_torus", m, (x, y + s / 6, z))

    def column(self, x, z, h, radius):
        self.box("column_base", (radius * 2.6, 0.15, radius * 2.6), (x, 0.075, z))
        self.cylinder("column_shaft", radius, h - 0.3, (x, 0.15, z))
        self.box("column_capital", (radius * 2.6, 0.15, radius * 2.6), (x, h - 0.075, z))

    def arch(self, x0, x1, z, y, depth=0.4, thickness=0.25, blocks=15, axis="x"):
        """A semicircular arch of voussoir blocks springing from (x0, y) to (x1, y)."""
        rad = abs(x1 - x0) / 2
        cx = (x0 + x1) / 2
        for i in range(blocks):
            a0 = math.pi * i / blocks
            a1 = math.pi * (i + 1) / blocks
            am = (a0 + a1) / 2
            length = 2 * (rad + thickness / 2) * math.sin((a1 - a0) / 2) * 1.04
            px, py = cx + (rad + thickness / 2) * math.cos(am), y + (rad + thickness / 2) * math.sin(am)
            m = trimesh.creation.box((thickness, length, depth))
            m.apply_transform(trimesh.transformations.rotation_matrix(am, (0, 0, 1)))
            if axis == "x":
                self.add("arch_block", m, (px, py, z))
            else:
                m.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, (0, 1, 0)))
                self.add("arch_block", m, (z, py, px))
        # spandrel wall above the arch
        top = y + rad + thickness
        if axis == "x":
            self.box("spandrel", (2 * rad + 2 * thickness, 0.3, depth), (cx, top + 0.15, z))
        else:
            self.box("spandrel", (depth, 0.3, 2 * rad + 2 * thickness), (z, top + 0.15, cx))

    def stair_flight(self, x, z, width, steps, rise, run, rot=0.0, y0=0.0, rails=True):
        c, s = math.cos(rot), math.sin(rot)
        for i in range(steps):
            u = (i + 0.5) * run
            h = y0 + (i + 1) * rise
            self.box("step", (width, rise, run), (x + s * u, h - rise / 2, z + c * u), rot)
            if rails and i % 2 == 0:
                for side in (-1, 1):
                    px = x + c * side * width / 2 + s * u
                    pz = z - s * side * width / 2 + c * u
                    self.cylinder("baluster", 0.012, 0.9, (px, h, pz), sections=8)
        if rails:
            length = math.hypot(steps * run, steps * rise)
            ang = math.atan2(steps * rise, steps * run)
            for side in (-1, 1):
                m = trimesh.creation.cylinder(radius=0.02, height=length, sections=8)
                rx = trimesh.transformations.rotation_matrix(-ang, (1, 0, 0))
                m.apply_transform(rx)
                m.apply_transform(trimesh.transformations.rotation_matrix(rot, (0, 1, 0)))
                mid_u = steps * run / 2
                px = x + c * side * width / 2 + s * mid_u
                pz = z - s * side * width / 2 + c * mid_u
                self.add("handrail", m, (px, y0 + steps * rise / 2 + 0.9, pz))

    def leaves(self, x, y, z, count, size):
        r = self.rng
        for _ in range(count):
            w = size * r.uniform(0.5, 1.5)
            v = np.array([[-w / 2, 0, 0], [w / 2, 0, 0], [0, 0, w * 1.5]], float)
            m = trimesh.Trimesh(v, [[0, 1, 2]], process=False)
            rot = trimesh.transformations.random_rotation_matrix(r.random(3))
            self.add("leaf", m, (x + r.normal(0, size * 2), y + r.normal(0, size * 2),
                                 z + r.normal(0, size * 2)), rotate=rot)

    def heightfield(self, size, n, amp):
        r = self.rng
        g = np.zeros((n, n))
        for octave in range(5):
            k = 2 ** (octave + 1)
            coarse = r.normal(0, amp / (2 ** octave), (k + 1, k + 1))
            xs = np.linspace(0, k, n)
            i0 = np.clip(xs.astype(int), 0, k - 1)
            f = xs - i0
            a = coarse[i0][:, i0] * (1 - f)[None, :] + coarse[i0][:, i0 + 1] * f[None, :]
            b = coarse[i0 + 1][:, i0] * (1 - f)[None, :] + coarse[i0 + 1][:, i0 + 1] * f[None, :]
            g += a * (1 - f)[:, None] + b * f[:, None]
        xs = np.linspace(-size / 2, size / 2, n)
        X, Z = np.meshgrid(xs, xs)
        v = np.stack([X.ravel(), g.ravel(), Z.ravel()], axis=1)
        idx = np.arange(n * n).reshape(n, n)
        a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
        f = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3),
                            np.stack([b, c, d], -1).reshape(-1, 3)])
        self.add("terrain", trimesh.Trimesh(v, f, process=False))
        return lambda x, z: float(np.interp(x, xs, g[np.argmin(abs(xs - z))]))


def _room(b: _Builder, d: float):
    r = b.rng
    w, dd, h = r.uniform(4, 10), r.uniform(4, 10), r.uniform(2.5, 4)
    b.shell(w, dd, h, ceiling=r.random() < 0.8)
    for _ in range(int(r.integers(1, 4) * d)):
        b.table(r.uniform(-w / 3, w / 3), r.uniform(-dd / 3, dd / 3), r.uniform(0, math.pi))
    for _ in range(int(r.integers(2, 8) * d)):
        b.chair(r.uniform(-w / 2.5, w / 2.5), r.uniform(-dd / 2.5, dd / 2.5), r.uniform(0, 6.3))
    for _ in range(int(r.integers(1, 4) * d)):
        side = r.integers(0, 4)
        if side < 2:
            b.shelf(r.uniform(-w / 3, w / 3), (dd / 2 - 0.25) * (1 if side else -1), 0.0)
        else:
            b.shelf((w / 2 - 0.25) * (1 if side == 3 else -1), r.uniform(-dd / 3, dd / 3),
                    math.pi / 2)
    for _ in range(int(r.integers(3, 12) * d)):
        b.rest_object(r.uniform(-w / 2.2, w / 2.2), 0.0, r.uniform(-dd / 2.2, dd / 2.2), 0.3)
    if r.random() < 0.5:  # a plant: pole with leaves
        x, z = r.uniform(-w / 3, w / 3), r.uniform(-dd / 3, dd / 3)
        b.cylinder("pot", 0.2, 0.35, (x, 0, z))
        b.cylinder("stem", 0.015, 1.2, (x, 0.35, z), sections=8)
        b.leaves(x, 1.3, z, int(40 * d), 0.08)


def _corridor(b: _Builder, d: float):
    r = b.rng
    w, length, h = r.uniform(2, 4), r.uniform(12, 30), r.uniform(2.8, 5)
    b.shell(w, length, h, ceiling=True)
    n = int(r.integers(4, 10))
    for i in range(n):
        z = -length / 2 + (i + 0.5) * length / n
        if r.random() < 0.6:
            for side in (-1, 1):
                b.column(side * (w / 2 - 0.3), z, h, r.uniform(0.1, 0.2))
        if r.random() < 0.4:  # door recess frame
            side = r.choice([-1, 1])
            b.box("door_frame", (0.15, 2.2, 0.1), (side * (w / 2 - 0.08), 1.1, z - 0.5))
            b.box("door_frame", (0.15, 2.2, 0.1), (side * (w / 2 - 0.08), 1.1, z + 0.5))
            b.box("door_lintel", (0.15, 0.1, 1.1), (side * (w / 2 - 0.08), 2.25, z))
        if r.random() < 0.5:
            b.rest_object(r.uniform(-w / 3, w / 3), 0, z, 0.4)
    for _ in range(int(r.integers(0, 4) * d)):
        b.box("bench", (0.45, 0.45, 1.6), (r.choice([-1, 1]) * (w / 2 - 0.4), 0.225,
                                          r.uniform(-length / 2.5, length / 2.5)))


def _atrium(b: _Builder, d: float):
    r = b.rng
    w, dd, h = r.uniform(10, 20), r.uniform(16, 30), r.uniform(8, 14)
    b.shell(w, dd, h, ceiling=r.random() < 0.3)
    n = int(r.integers(3, 7))
    span = dd / n
    col_h = r.uniform(2.5, 4.0)
    for level in range(int(r.integers(1, 3))):
        y0 = level * (col_h + span / 2 + 0.8)
        if y0 + col_h > h:
            break
        for side in (-1, 1):
            x = side * (w / 2 - r.uniform(2, 3))
            for i in range(n + 1):
                z = -dd / 2 + i * span
                b.column(x, z, col_h, r.uniform(0.15, 0.3)) if level == 0 else \
                    b.box("pier", (0.4, col_h, 0.4), (x, y0 + col_h / 2, z))
            for i in range(n):
                z0, z1 = -dd / 2 + i * span, -dd / 2 + (i + 1) * span
                b.arch(z0, z1, x, y0 + col_h, axis="z")
            if level == 0:
                b.box("gallery", (abs(w / 2 - abs(x)) + 0.4, 0.2, dd),
                      (side * (w / 2 + abs(x)) / 2, col_h + span / 2 + 0.6, 0))
                # railing of thin poles on the gallery edge
                for i in range(int(dd / 0.3)):
                    b.cylinder("rail_pole", 0.015, 0.9, (x, col_h + span / 2 + 0.7,
                                                        -dd / 2 + i * 0.3), sections=6)
    for _ in range(int(r.integers(2, 8) * d)):
        b.rest_object(r.uniform(-w / 4, w / 4), 0, r.uniform(-dd / 3, dd / 3), 0.8)
    if r.random() < 0.7:
        b.leaves(r.uniform(-w / 4, w / 4), 1.5, r.uniform(-dd / 4, dd / 4), int(60 * d), 0.15)


def _stairs(b: _Builder, d: float):
    r = b.rng
    w, dd, h = r.uniform(6, 12), r.uniform(6, 12), r.uniform(5, 9)
    b.shell(w, dd, h, ceiling=r.random() < 0.5)
    rise, run = r.uniform(0.15, 0.2), r.uniform(0.25, 0.32)
    steps = int(min(h * 0.45 / rise, (dd - 2) / run))
    width = r.uniform(1.0, 2.0)
    x = r.uniform(-w / 4, w / 4)
    b.stair_flight(x, -dd / 2 + 0.5, width, steps, rise, run, 0.0, rails=True)
    top = steps * rise
    b.box("landing", (width * 2.5, 0.2, 1.5), (x, top - 0.1, -dd / 2 + 0.5 + steps * run + 0.75))
    b.cylinder("landing_post", 0.1, top - 0.2, (x - width, 0, -dd / 2 + 0.5 + steps * run + 0.75))
    if r.random() < 0.7:
        b.stair_flight(x + width * 1.2, -dd / 2 + 0.5 + steps * run, width, steps // 2, rise, run,
                       math.pi, y0=top, rails=True)
    for _ in range(int(r.integers(2, 8) * d)):
        b.rest_object(r.uniform(-w / 2.5, w / 2.5), 0, r.uniform(-dd / 2.5, dd / 2.5), 0.3)


def _terrain(b: _Builder, d: float):
    r = b.rng
    size = r.uniform(20, 60)
    height = b.heightfield(size, int(r.integers(64, 129)), r.uniform(0.5, 3.0))
    for _ in range(int(r.integers(10, 40) * d)):
        x, z = r.uniform(-size / 2.5, size / 2.5, 2)
        y = height(x, z)
        k = r.random()
        if k < 0.4:
            m = trimesh.creation.icosphere(subdivisions=1, radius=r.uniform(0.2, 1.5))
            m.vertices *= r.uniform(0.6, 1.4, 3)
            b.add("rock", m, (x, y, z))
        elif k < 0.7:
            hgt = r.uniform(1, 5)
            b.cylinder("pole", r.uniform(0.02, 0.08), hgt, (x, y - 0.2, z), sections=8)
            if r.random() < 0.5:
                b.leaves(x, y + hgt, z, int(20 * d), 0.2)
        else:
            b.box("block", r.uniform(0.3, 2.0, 3), (x, y + 0.3, z), r.uniform(0, 6.3))


def _clutter(b: _Builder, d: float):
    r = b.rng
    size = r.uniform(3, 8)
    b.box("ground", (size * 3, 0.1, size * 3), (0, -0.05, 0))
    if r.random() < 0.6:
        b.box("back_wall", (size * 3, size, 0.1), (0, size / 2, -size * 0.8))
    # stacks: boxes resting on boxes
    for _ in range(int(r.integers(2, 6) * d)):
        x, z = r.uniform(-size / 2, size / 2, 2)
        y = 0.0
        for _ in range(int(r.integers(1, 5))):
            s = r.uniform(0.2, 1.0, 3)
            b.box("stack_box", s, (x + r.normal(0, 0.05), y + s[1] / 2, z + r.normal(0, 0.05)),
                  r.uniform(0, 6.3))
            y += s[1]
    # interpenetrating primitives
    for _ in range(int(r.integers(5, 20) * d)):
        p = np.array([r.uniform(-size / 2, size / 2), r.uniform(0, size / 3),
                      r.uniform(-size / 2, size / 2)])
        k = r.integers(0, 3)
        if k == 0:
            m = trimesh.creation.icosphere(subdivisions=2, radius=r.uniform(0.1, 0.6))
        elif k == 1:
            m = trimesh.creation.capsule(height=r.uniform(0.2, 1.0), radius=r.uniform(0.05, 0.3))
        else:
            m = trimesh.creation.box(r.uniform(0.1, 0.8, 3))
        rot = trimesh.transformations.random_rotation_matrix(r.random(3))
        b.add("prim", m, p, rotate=rot)
    for _ in range(int(r.integers(5, 15) * d)):
        b.rest_object(r.uniform(-size / 2, size / 2), 0, r.uniform(-size / 2, size / 2), 0.3)
    if r.random() < 0.5:
        b.leaves(0, size / 4, 0, int(50 * d), 0.1)


_KIND_FN = {"room": _room, "corridor": _corridor, "atrium": _atrium, "stairs": _stairs,
            "terrain": _terrain, "clutter": _clutter}


def generate(spec: SceneSpec) -> Scene:
    """Build the scene ``spec`` describes; the same spec always gives the same triangles."""
    if spec.kind not in _KIND_FN:
        raise ValueError(f"unknown procedural scene kind {spec.kind!r}; expected one of {KINDS}")
    rng = np.random.default_rng([spec.seed, KINDS.index(spec.kind)])
    b = _Builder(rng)
    _KIND_FN[spec.kind](b, spec.detail)
    meshes = []
    for i, (name, m) in enumerate(b.parts):
        meshes.append(Mesh(f"{name}_{i}", np.asarray(m.vertices, np.float64) * spec.scale,
                           np.asarray(m.faces, np.int64), None))
    return Scene(meshes, f"{spec.kind}_{spec.seed}", {"generator": "procedural", **spec.to_dict()})


def random_spec(seed: int, kind: str | None = None, scale_range=(0.01, 100.0)) -> SceneSpec:
    """A spec for ``seed``: the kind cycles/draws from KINDS, the scale is log-uniform."""
    rng = np.random.default_rng([seed, 7919])
    kind = kind or KINDS[int(rng.integers(0, len(KINDS)))]
    lo, hi = np.log(scale_range[0]), np.log(scale_range[1])
    return SceneSpec(kind, seed, float(np.exp(rng.uniform(lo, hi))))


def default_scene() -> Scene:
    """The built-in scene the demo uses: a furnished room at unit scale."""
    return generate(SceneSpec("room", seed=1, scale=1.0))
