"""Dataset recipes: which scenes, how many cameras and frames, resolution, rays, radius.

A recipe is plain data (JSON-able). Built-in recipes:

* ``tiny`` — CI: 3 small procedural scenes (2 train, 1 val), 32², a few rays. Under a minute.
* ``default`` — what the shipped model trains on: 18 training scenes (13 procedural of every
  kind + 5 built from ``../shared/assets``, Sponza excluded) and 2 validation scenes; 256²;
  8 cameras per scene on paths; training GT at 289 rays (per-pixel standard error ≤ 0.5/√289 =
  0.0294), validation GT at 4096 rays.
* ``real`` — what the shipped model trains on from now on: 27 real scenes from
  ``../shared/assets`` (interiors walked at eye height, exteriors, vehicles, statues and scans,
  CAD parts, props, a voxel world) and 8 procedural ones (under a third of the pairs) for
  training, and a **real validation split** of 5 real scenes of different kinds (an interior, an
  exterior, a vehicle, a statue, a CAD part), never trained on; 256², one distinct traced view
  per pair (no stored rotations: training rotates and flips itself), field of view drawn per
  camera in 30–90°, R drawn per camera around the scene's base radius; training GT at 32
  stratified rays (per-pixel noise RMSE ≈ 0.018 to the converged GT, measured on 15 validation
  views), validation GT at 1024 stratified rays (GT-vs-GT SSIM 0.9987, the ceiling
  ``deepao eval`` reports).
* ``paper`` — the paper's scale: 42,000 pairs at 512² from 15 + 2 scenes.
* ``sponza`` — the generalisation test: Crytek Sponza (McGuire's cleaned version, metres) as a
  ``test`` split only, 256², 3 cameras × 4 frames, GT at 4096 rays. ``test`` scenes are never
  trained or validated on (training reads ``train`` and ``val`` only), and Sponza may only be a
  ``test`` scene.

A recipe may also be a JSON file with the same fields.
"""

from __future__ import annotations

import json
from dataclasses import MISSING, asdict, dataclass, field
from pathlib import Path

from deepao.engine.errors import InputError
from deepao.engine.scene import PROCEDURAL_KINDS

ROTATIONS = (0, 90, 180, 270)
# Scene kinds built from asset files (the rest are procedural kinds):
#   asset    — one file, cameras walk inside it (the older recipes' kind);
#   interior — one file, cameras at eye height above the floor below them, under a ceiling;
#   exterior — one file, cameras at eye height above the ground, or orbiting a point of it;
#   object   — one file normalised to 1 unit, resting on a ground plane, orbited at several
#              distances (vehicles, statues, scans, CAD parts, props);
#   objects  — several files composed on a floor before a wall.
ASSET_KINDS = ("asset", "interior", "exterior", "object", "objects")
SPLITS = ("train", "val", "test")    # test: generalisation only, never read by training


@dataclass
class SceneEntry:
    """One scene of a recipe: procedural (kind + seed + scale) or built from asset files."""
    name: str
    split: str                    # "train" | "val"
    kind: str                     # procedural kind, or one of ASSET_KINDS
    seed: int = 0
    scale: float = 1.0
    assets: list = field(default_factory=list)   # paths relative to the assets folder
    radius: float | None = None   # world-space AO radius; None: derived from the scene scale
    metres_per_unit: float | None = None   # asset scale, when known: eye height and R in metres
    cameras: int | None = None    # cameras of this scene (None: the recipe's cameras_per_scene)

    def __post_init__(self):
        if self.kind not in PROCEDURAL_KINDS + ASSET_KINDS:
            raise InputError(f"scene {self.name!r}: kind {self.kind!r}: expected a procedural "
                             f"kind ({', '.join(PROCEDURAL_KINDS)}) or an asset kind "
                             f"({', '.join(ASSET_KINDS)})")
        if self.split not in SPLITS:
            raise InputError(f"scene {self.name!r}: split must be one of {', '.join(SPLITS)}, "
                             f"got {self.split!r}")
        if self.kind in ASSET_KINDS and self.kind != "objects" and len(self.assets) != 1:
            raise InputError(f"scene {self.name!r}: kind {self.kind!r} takes exactly one asset "
                             f"file, got {len(self.assets)}")
        if self.metres_per_unit is not None and not self.metres_per_unit > 0:
            raise InputError(f"scene {self.name!r}: metres_per_unit must be > 0")
        if self.cameras is not None and self.cameras < 1:
            raise InputError(f"scene {self.name!r}: cameras must be >= 1")
        for a in self.assets:
            if "sponza" in str(a).lower() and self.split != "test":
                raise InputError(f"scene {self.name!r}: Sponza is a generalisation test and is "
                                 "never trained or validated on (use split 'test')")


@dataclass
class Recipe:
    name: str
    scenes: list
    resolution: int = 512             # the default recipe sets 256 (see its docstring)
    cameras_per_scene: int = 8
    frames_per_camera: int = 8
    val_frames_per_camera: int | None = None  # validation frames (4096-ray GT is costly)
    rotations: tuple = ROTATIONS
    fov_y: float = 50.0
    fov_range: tuple | None = None   # (lo, hi) degrees: draw per camera instead of fov_y
    rays_train: int = 289
    rays_val: int = 4096
    radius_fraction: float = 0.04     # asset scenes: R = fraction × bounding-box diagonal
    radius_metres: float = 0.5        # procedural scenes: R = this × scene scale
    radius_jitter: tuple | None = None   # (lo, hi): R × a log-uniform factor drawn per camera
    seed: int = 0

    def __post_init__(self):
        self.scenes = [s if isinstance(s, SceneEntry) else
                       _fields(SceneEntry, s, f"scene {k} ({s.get('name', 'unnamed')})"
                               if isinstance(s, dict) else f"scene {k}")
                       for k, s in enumerate(self.scenes)]
        names = [s.name for s in self.scenes]
        if len(set(names)) != len(names):
            raise InputError(f"recipe {self.name!r}: scene names must be unique")
        has = {s.split for s in self.scenes}
        if not ({"train", "val"} <= has or has == {"test"}):
            raise InputError(f"recipe {self.name!r}: needs at least one train and one val scene "
                             "(or only test scenes, for a generalisation set)")
        self.rotations = tuple(int(r) for r in self.rotations)
        if any(r not in ROTATIONS for r in self.rotations):
            raise InputError(f"recipe {self.name!r}: rotations must be among {ROTATIONS}")
        if self.radius_jitter is not None:
            self.radius_jitter = tuple(float(x) for x in self.radius_jitter)
            if len(self.radius_jitter) != 2 or not 0 < self.radius_jitter[0] <= \
                    self.radius_jitter[1]:
                raise InputError(f"recipe {self.name!r}: radius_jitter must be (lo, hi) with "
                                 "0 < lo <= hi")
        if self.fov_range is not None:
            self.fov_range = tuple(float(x) for x in self.fov_range)
        if not 1 <= self.resolution <= 8192:
            raise InputError(f"recipe {self.name!r}: resolution must be in 1..8192")

    def scenes_of(self, split: str) -> list:
        return [s for s in self.scenes if s.split == split]

    def frames_for(self, split: str) -> int:
        if split != "train" and self.val_frames_per_camera is not None:
            return self.val_frames_per_camera
        return self.frames_per_camera

    def rays_for(self, split: str) -> int:
        """Validation and test GT is converged (``rays_val``); training GT may be noisier."""
        return self.rays_train if split == "train" else self.rays_val

    def cameras_of(self, entry: SceneEntry) -> int:
        return entry.cameras if entry.cameras is not None else self.cameras_per_scene

    @property
    def n_pairs(self) -> int:
        return sum(self.cameras_of(s) * self.frames_for(s.split) * len(self.rotations)
                   for s in self.scenes)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["rotations"] = list(self.rotations)
        for k in ("fov_range", "radius_jitter"):
            if d[k] is not None:
                d[k] = list(d[k])
        for sc in d["scenes"]:          # new fields only when set: older recipes stay identical
            for k in ("metres_per_unit", "cameras"):
                if sc[k] is None:
                    del sc[k]
        if d["radius_jitter"] is None:
            del d["radius_jitter"]
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str = "recipe") -> "Recipe":
        try:
            return _fields(cls, d, "recipe")
        except (InputError, TypeError, ValueError) as exc:   # TypeError: a field's wrong type
            raise InputError(f"{where}: {exc}") from None


def _fields(cls, d, where: str):
    """``cls(**d)`` for a recipe or scene dataclass, with InputError naming ``where`` and the
    fields at fault when ``d`` is no object, lacks a required field or has an unknown one."""
    if not isinstance(d, dict):
        raise InputError(f"{where}: expected a JSON object, got {type(d).__name__}")
    fields = cls.__dataclass_fields__
    required = [k for k, f in fields.items()
                if f.default is MISSING and f.default_factory is MISSING]
    unknown = sorted(set(d) - set(fields))
    if unknown:
        raise InputError(f"{where}: unknown field(s) {', '.join(unknown)}; expected "
                         f"{', '.join(fields)}")
    missing = [k for k in required if k not in d]
    if missing:
        raise InputError(f"{where}: missing field(s) {', '.join(missing)} (required: "
                         f"{', '.join(required)})")
    return cls(**d)


def _procedural(prefix, kinds_seeds, split, scale=1.0):
    return [SceneEntry(f"{prefix}{k}_{s}", split, k, s, scale) for k, s in kinds_seeds]


def tiny() -> Recipe:
    return Recipe("tiny", _procedural("", [("room", 11), ("clutter", 12)], "train")
                  + _procedural("", [("stairs", 13)], "val"),
                  resolution=32, cameras_per_scene=2, frames_per_camera=2, rays_train=16,
                  rays_val=64)


OBJECTS = ["stanford_bunny/bunny.obj", "teapot/teapot.obj", "armadillo/Armadillo.ply",
           "spot/spot.obj", "fandisk/fandisk.obj"]


def _default_scenes(scale_cycle=(1.0, 0.01, 30.0, 0.1, 3.0)):
    kinds = [("room", 101), ("room", 102), ("room", 103), ("corridor", 104), ("corridor", 105),
             ("atrium", 106), ("atrium", 107), ("stairs", 108), ("stairs", 109),
             ("terrain", 110), ("terrain", 111), ("clutter", 112), ("clutter", 113)]
    train = [SceneEntry(f"{k}_{s}", "train", k, s, scale_cycle[i % len(scale_cycle)])
             for i, (k, s) in enumerate(kinds)]
    train += [
        SceneEntry("conference", "train", "asset", assets=["conference/conference.obj"]),
        SceneEntry("fireplace_room", "train", "asset",
                   assets=["fireplace_room/fireplace_room.obj"]),
        SceneEntry("staircase", "train", "asset", assets=["staircase/staircase.obj"]),
        SceneEntry("cornell_box", "train", "asset",
                   assets=["cornell_box/CornellBox-Original.obj"]),
        SceneEntry("objects", "train", "objects", seed=114, assets=list(OBJECTS)),
    ]
    val = [SceneEntry("val_room_901", "val", "room", 901, 2.0),
           SceneEntry("val_atrium_902", "val", "atrium", 902, 0.5)]
    return train + val


def default() -> Recipe:
    return Recipe("default", _default_scenes(), resolution=256, cameras_per_scene=8,
                  frames_per_camera=9, val_frames_per_camera=3)


def paper() -> Recipe:
    # 15 train + 2 val scenes; 17 × 8 cameras × 78 frames × 4 rotations = 42,432 ≈ 42,000 pairs.
    scenes = [s for s in _default_scenes() if s.split == "train"][:15] + \
        [s for s in _default_scenes() if s.split == "val"]
    return Recipe("paper", scenes, resolution=512, cameras_per_scene=8, frames_per_camera=78)


def sponza() -> Recipe:
    return Recipe("sponza", [SceneEntry("sponza", "test", "asset",
                                        assets=["sponza/sponza_mcguire.obj"])],
                  resolution=256, cameras_per_scene=3, frames_per_camera=4, rotations=(0,))


# The real-scene recipe. Interiors get more cameras (they are where screen-space AO is worst and
# where users render); metres_per_unit from the assets README where it states the units.
_REAL_TRAIN = [
    # name, kind, file, metres_per_unit, cameras
    ("conference", "interior", "conference/conference.obj", 0.003, 70),
    ("fireplace_room", "interior", "fireplace_room/fireplace_room.obj", 1.0, 70),
    ("staircase", "interior", "staircase/staircase.obj", 1.0, 60),
    ("cornell_box", "interior", "cornell_box/CornellBox-Original.obj", 1.3, 30),
    ("country_kitchen", "interior", "country_kitchen/country_kitchen.glb", 1.0, 70),
    ("holodeck", "interior", "holodeck/holodeck.obj", 0.01, 50),
    ("botanists_study", "interior", "botanists_study/botanists_study.obj", 1.0, 50),
    ("lost_empire", "interior", "lost_empire/lost_empire.obj", 1.0, 70),
    ("japanese_temple", "exterior", "japanese_temple/japanese_temple.obj", 0.4, 50),
    ("macross_city_diorama", "exterior", "macross_city_diorama/macross_city_diorama.obj",
     20.0, 60),
    ("scrub_pine", "object", "scrub_pine/scrubPine.obj", None, 25),
    ("sports_car", "object", "sports_car/sportsCar.obj", None, 45),
    ("lamborghini_huracan", "object", "lamborghini_huracan/lamborghini_huracan.obj", None, 45),
    ("ingenuity", "object", "ingenuity/ingenuity.obj", None, 35),
    ("f16", "object", "f16/f16.obj", None, 30),
    ("boat", "object", "boat/boat.obj", None, 30),
    ("ugolino", "object", "ugolino/ugolino.obj", None, 40),
    ("demosthenes", "object", "demosthenes/demosthenes-low-res.obj", None, 30),
    ("stanford_bunny", "object", "stanford_bunny/bunny.obj", None, 30),
    ("armadillo", "object", "armadillo/Armadillo.ply", None, 30),
    ("spot", "object", "spot/spot.obj", None, 25),
    ("fandisk", "object", "fandisk/fandisk.obj", None, 30),
    ("fm1_satellite", "object", "fm1_satellite/fm1_satellite.obj", None, 40),
    ("teapot", "object", "teapot/teapot.obj", None, 25),
    ("mori_knob", "object", "mori_knob/testObj.obj", None, 30),
    ("terrarium_robots", "object", "terrarium_robots/terrarium_robots.obj", None, 40),
]
_REAL_VAL = [   # one of each kind the issue names; never trained on
    ("val_kitchenette", "interior", "kitchenette/kitchenette.obj", 0.001, 10),
    ("val_japanese_bridge_garden", "exterior",
     "japanese_bridge_garden/japanese_bridge_garden.obj", 1.0, 6),
    ("val_vino_scooter", "object", "vino_scooter/vino_scooter.obj", None, 6),
    ("val_lion_statue", "object", "lion_statue/lionstatue.obj", None, 6),
    ("val_rocker_arm", "object", "rocker_arm/rocker-arm.obj", None, 6),
]
_REAL_PROCEDURAL = [("room", 201, 1.0), ("room", 202, 0.01), ("corridor", 203, 30.0),
                    ("atrium", 204, 0.1), ("stairs", 205, 3.0), ("terrain", 206, 1.0),
                    ("clutter", 207, 0.3), ("clutter", 208, 10.0)]


def real() -> Recipe:
    scenes = [SceneEntry(n, "train", k, seed=i, assets=[f], metres_per_unit=m, cameras=c)
              for i, (n, k, f, m, c) in enumerate(_REAL_TRAIN)]
    scenes += [SceneEntry(f"{k}_{s}", "train", k, s, sc, cameras=30)
               for k, s, sc in _REAL_PROCEDURAL]
    scenes += [SceneEntry(n, "val", k, seed=100 + i, assets=[f], metres_per_unit=m, cameras=c)
               for i, (n, k, f, m, c) in enumerate(_REAL_VAL)]
    return Recipe("real", scenes, resolution=256, cameras_per_scene=30, frames_per_camera=12,
                  val_frames_per_camera=2, rotations=(0,), fov_range=(30.0, 90.0),
                  rays_train=32, rays_val=1024, radius_jitter=(0.5, 2.0), seed=7)


BUILTIN = {"tiny": tiny, "default": default, "real": real, "paper": paper, "sponza": sponza}


def load_recipe(name_or_file) -> Recipe:
    """A built-in recipe by name, or a recipe JSON file."""
    key = str(name_or_file)
    if key in BUILTIN:
        return BUILTIN[key]()
    p = Path(key)
    if not p.is_file():
        raise InputError(f"--recipe {key!r}: neither a built-in recipe "
                         f"({', '.join(BUILTIN)}) nor a file")
    try:
        d = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(d, dict):
        raise InputError(f"{p}: a recipe must be a JSON object")
    return Recipe.from_dict(d, where=str(p))
