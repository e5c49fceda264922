"""Dataset recipes: which scenes, how many cameras and frames, resolution, rays, radius.

A recipe is plain data (JSON-able). Built-in recipes:

* ``tiny`` — CI: 3 small procedural scenes (2 train, 1 val), 32², a few rays. Under a minute.
* ``default`` — what the shipped model trains on: 18 training scenes (13 procedural of every
  kind + 5 built from ``../shared/assets``, Sponza excluded) and 2 validation scenes; 256²;
  8 cameras per scene on paths; training GT at 289 rays (per-pixel standard error ≤ 0.5/√289 =
  0.0294), validation GT at 4096 rays.
* ``paper`` — the paper's scale: 42,000 pairs at 512² from 15 + 2 scenes.
* ``sponza`` — the generalisation test: Crytek Sponza (McGuire's cleaned version, metres) as a
  ``test`` split only, 256², 3 cameras × 4 frames, GT at 4096 rays. ``test`` scenes are never
  trained or validated on (training reads ``train`` and ``val`` only), and Sponza may only be a
  ``test`` scene.

A recipe may also be a JSON file with the same fields.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from deepao.engine.errors import InputError

ROTATIONS = (0, 90, 180, 270)
SPLITS = ("train", "val", "test")    # test: generalisation only, never read by training


@dataclass
class SceneEntry:
    """One scene of a recipe: procedural (kind + seed + scale) or built from asset files."""
    name: str
    split: str                    # "train" | "val"
    kind: str                     # procedural kind, or "asset" / "objects"
    seed: int = 0
    scale: float = 1.0
    assets: list = field(default_factory=list)   # paths relative to the assets folder
    radius: float | None = None   # world-space AO radius; None: derived from the scene scale

    def __post_init__(self):
        if self.split not in SPLITS:
            raise InputError(f"scene {self.name!r}: split must be one of {', '.join(SPLITS)}, "
                             f"got {self.split!r}")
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
    seed: int = 0

    def __post_init__(self):
        self.scenes = [s if isinstance(s, SceneEntry) else SceneEntry(**s) for s in self.scenes]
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

    @property
    def n_pairs(self) -> int:
        return sum(self.cameras_per_scene * self.frames_for(s.split) * len(self.rotations)
                   for s in self.scenes)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["rotations"] = list(self.rotations)
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str = "recipe") -> "Recipe":
        try:
            return cls(**d)
        except TypeError as exc:
            raise InputError(f"{where}: {exc}") from None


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


BUILTIN = {"tiny": tiny, "default": default, "paper": paper, "sponza": sponza}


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
