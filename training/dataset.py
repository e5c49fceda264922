"""Dataset builder: depth/normal/AO triples from a recipe, resumable, sharded, distributable.

Layout of a built dataset ``OUT/``::

    manifest.json                     recipe, scenes (how each was made, radius), split, pairs
    shards/<id>.json                  one record per finished shard (written last, atomically)
    <split>/<scene>/c<cc>_f<ff>_r<rrr>/{depth,normal,ao}.exr

A shard is one (scene, camera) pair: its camera path, every frame and every rotation. Shards are
deterministic by index (all randomness is seeded from the recipe seed, scene and camera), so any
engine can run them in any order and produce the same bytes. A shard's pair folders are written
under a temporary name and renamed into place; its record appears only once all its pairs have,
so a killed run resumes by skipping shards that have a record.

Rotations by 90/180/270° about the view axis are exact image rotations of the traced frame
(square images): depth and AO rotate, normals rotate with them in the view plane.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from deepao.engine import exr
from deepao.engine.atomic import atomic_path, atomic_write_text
from deepao.engine.assets import assets_dir
from deepao.engine.errors import InputError
from deepao.engine.procedural import SceneSpec, generate
from deepao.engine.scene import Mesh, Scene, load_scene

from .cameras import NoCameraPath, camera_path
from .recipes import Recipe, SceneEntry

MANIFEST_VERSION = 1


@dataclass(frozen=True)
class Shard:
    index: int
    scene: int      # index into recipe.scenes
    camera: int


def shards_of(recipe: Recipe) -> list[Shard]:
    out = []
    for si, entry in enumerate(recipe.scenes):
        for c in range(recipe.cameras_of(entry)):
            out.append(Shard(len(out), si, c))
    return out


# ------------------------------------------------------------------------------- scenes
def _objects_scene(entry: SceneEntry, root: Path) -> Scene:
    """Public object models normalised to ~1 unit, resting on a floor before a back wall."""
    import trimesh

    rng = np.random.default_rng([entry.seed, 31])
    meshes = []
    n = len(entry.assets)
    cols = int(np.ceil(np.sqrt(n)))
    for i, rel in enumerate(entry.assets):
        sc = load_scene(root / rel)
        v = np.concatenate([m.vertices for m in sc.meshes])
        lo, hi = v.min(0), v.max(0)
        s = 1.0 / float((hi - lo).max())
        ang = rng.uniform(0, 2 * np.pi)
        rot = trimesh.transformations.rotation_matrix(ang, (0, 1, 0))[:3, :3]
        gx, gz = (i % cols - (cols - 1) / 2) * 1.4, (i // cols - (cols - 1) / 2) * 1.4
        for m in sc.meshes:
            p = (m.vertices - (lo + hi) / 2) * s
            p[:, 1] += 0.5 * (hi - lo)[1] * s         # rest on y = 0
            p = p @ rot.T + [gx, 0, gz]
            nrm = None if m.normals is None else (m.normals @ rot.T.astype(np.float32))
            meshes.append(Mesh(f"{Path(rel).stem}_{m.name}", p, m.faces, nrm))
    w = cols * 1.4 + 1.5
    for name, size, c in [("floor", (w, 0.05, w), (0, -0.025, 0)),
                          ("back_wall", (w, 2.0, 0.05), (0, 1.0, -w / 2))]:
        b = trimesh.creation.box(size)
        b.apply_translation(c)
        meshes.append(Mesh(name, np.asarray(b.vertices, float), np.asarray(b.faces), None))
    return Scene(meshes, entry.name, {"generator": "objects", "assets": list(entry.assets),
                                      "seed": entry.seed})


def _object_scene(entry: SceneEntry, root: Path) -> Scene:
    """One public model normalised to 1 unit (largest extent), resting on a ground plane."""
    import trimesh

    sc = load_scene(root / entry.assets[0])
    lo, hi = sc.bounds()
    s = 1.0 / float((hi - lo).max())
    centre = np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
    meshes = [Mesh(m.name, (m.vertices - centre) * s, m.faces, m.normals) for m in sc.meshes]
    g = trimesh.creation.box((GROUND_SIZE, 0.02, GROUND_SIZE))
    g.apply_translation((0, -0.01, 0))
    meshes.append(Mesh("ground", np.asarray(g.vertices, float), np.asarray(g.faces), None))
    return Scene(meshes, entry.name, {"generator": "object", "assets": list(entry.assets),
                                      "normalised_by": s})


GROUND_SIZE = 40.0      # the ground plane under a normalised object, in object sizes


def build_scene(entry: SceneEntry, assets=None) -> Scene:
    """The Scene of a recipe entry (procedural, one asset file, or composed objects)."""
    if entry.kind in ("asset", "interior", "exterior"):
        root = assets_dir(assets)
        if len(entry.assets) != 1:
            raise InputError(f"scene {entry.name!r}: kind {entry.kind!r} takes exactly one file")
        sc = load_scene(root / entry.assets[0])
        sc.name = entry.name
        sc.info = {"generator": entry.kind, "assets": list(entry.assets)}
        return sc
    if entry.kind == "object":
        return _object_scene(entry, assets_dir(assets))
    if entry.kind == "objects":
        return _objects_scene(entry, assets_dir(assets))
    sc = generate(SceneSpec(entry.kind, entry.seed, entry.scale))
    sc.name = entry.name
    return sc


def scene_radius(recipe: Recipe, entry: SceneEntry, scene: Scene) -> float:
    """The scene's base AO radius R (world units); a recipe's radius_jitter varies it per
    camera."""
    if entry.radius is not None:
        return float(entry.radius)
    if entry.metres_per_unit is not None:
        return float(recipe.radius_metres / entry.metres_per_unit)
    if entry.kind == "object":
        return OBJECT_RADIUS
    if entry.kind in ("asset", "objects", "interior", "exterior"):
        return float(recipe.radius_fraction * scene.diagonal) if entry.kind == "asset" else 0.3
    return float(recipe.radius_metres * entry.scale)


EYE_HEIGHT_M = 1.6      # interior and exterior cameras: eye height above the floor (metres)
OBJECT_RADIUS = 0.12    # base R of a normalised object: 12 % of its largest extent


@lru_cache(maxsize=2)
def _scene_cached(entry_json: str, assets):
    entry = SceneEntry(**json.loads(entry_json))
    return build_scene(entry, assets)


# ------------------------------------------------------------------------------- shards
def rot90(depth, normal, ao, k: int):
    """Rotate (…,H,W) content counter-clockwise by 90°·k, turning the (…,3,H,W) normals with
    it: (x, y) → (−y, x) per quarter turn. Returns contiguous copies."""
    d = np.rot90(depth, k, axes=(-2, -1))
    a = np.rot90(ao, k, axes=(-2, -1))
    n = np.rot90(normal, k, axes=(-2, -1)).copy()
    x, y = n[..., 0, :, :].copy(), n[..., 1, :, :].copy()
    for _ in range(k % 4):
        x, y = -y, x
    n[..., 0, :, :], n[..., 1, :, :] = x, y
    return d.copy(), n, a.copy()


def rotate_pair(depth, normal, ao, degrees: int):
    """Rotate a view's H×W buffers (normals H×W×3) counter-clockwise by ``degrees`` (a
    multiple of 90)."""
    d, n, a = rot90(depth, np.moveaxis(normal, -1, 0), ao, (degrees // 90) % 4)
    return d, np.ascontiguousarray(np.moveaxis(n, 0, -1)), a


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def shard_seed(recipe: Recipe, shard: Shard) -> int:
    return int(np.random.SeedSequence([recipe.seed, shard.scene, shard.camera]).generate_state(1)[0])


def build_shard(out, recipe_dict: dict, shard_index: int, assets=None, threads=None,
                _ctx=[None]) -> dict:
    """Build one shard (idempotent); return its record. Safe to call from any worker process."""
    from deepao.engine.context import create_context
    from deepao.engine.groundtruth import GroundTruthRenderer

    recipe = Recipe.from_dict(recipe_dict)
    out = Path(out)
    shard = shards_of(recipe)[shard_index]
    rec_path = out / "shards" / f"{shard.index:05d}.json"
    if rec_path.is_file():
        return json.loads(rec_path.read_text())
    entry = recipe.scenes[shard.scene]
    scene = _scene_cached(json.dumps(entry.__dict__, sort_keys=True), assets)
    if _ctx[0] is None:
        _ctx[0] = create_context()
    gtr = GroundTruthRenderer(_ctx[0], scene, threads=threads)
    seed = shard_seed(recipe, shard)
    rng = np.random.default_rng(seed)
    radius = scene_radius(recipe, entry, scene)
    diag = scene.diagonal
    near, far = 1e-4 * diag, 4.0 * diag
    fov = recipe.fov_y if recipe.fov_range is None else float(rng.uniform(*recipe.fov_range))
    frames = recipe.frames_for(entry.split)
    rays = recipe.rays_for(entry.split)
    if recipe.radius_jitter is not None:
        lo_j, hi_j = np.log(recipe.radius_jitter)
        radius *= float(np.exp(rng.uniform(lo_j, hi_j)))
    eye_height = None if entry.metres_per_unit is None else EYE_HEIGHT_M / entry.metres_per_unit
    try:
        cams = camera_path(gtr.tracer, rng, entry.kind, frames, recipe.resolution, fov, near,
                           far, eye_height=eye_height)
    except NoCameraPath as exc:         # a camera with no acceptable view: a shard of no pairs
        cams, no_path = [], str(exc)
    else:
        no_path = None
    pairs = []
    t0 = time.perf_counter()
    for f, cam in enumerate(cams):
        gt = gtr.render(cam, radius, rays, seed=seed + 7919 * (f + 1))
        for rot in recipe.rotations:
            rel = Path(entry.split) / entry.name / f"c{shard.camera:02d}_f{f:02d}_r{rot:03d}"
            final = out / rel
            d, n, a = rotate_pair(gt.gbuffer.depth, gt.gbuffer.normal, gt.ao, rot)
            if not final.is_dir():
                tmp = atomic_path(final)        # a folder: its files, then one rename
                if tmp.exists():
                    shutil.rmtree(tmp)
                tmp.mkdir(parents=True)
                exr.write_depth(tmp / "depth.exr", d)
                exr.write_normal(tmp / "normal.exr", n)
                exr.write_ao(tmp / "ao.exr", a)
                os.replace(tmp, final)
            cam_d = cam.to_dict()
            cam_d["roll_degrees"] = rot
            pairs.append({
                "path": str(rel), "split": entry.split, "scene": entry.name,
                "camera": shard.camera, "frame": f, "rotation": rot, "seed": gt.seed,
                "radius": radius, "rays": rays, "view": cam_d,
                "coverage": float((d > 0).mean()), "ao_mean": float(a[d > 0].mean())
                if (d > 0).any() else 1.0,
                "depth_range": [float(d[d > 0].min()), float(d[d > 0].max())]
                if (d > 0).any() else [0.0, 0.0],
                "sha256": {k: sha256(final / f"{k}.exr") for k in ("depth", "normal", "ao")},
            })
    gtr.release()
    record = {"shard": shard.index, "scene": entry.name, "split": entry.split,
              "camera": shard.camera, "seed": seed, "radius": radius, "rays": rays,
              "fov_y": fov, "pairs": pairs, "scene_info": _jsonable(scene.info),
              "n_triangles": scene.n_triangles, "no_camera_path": no_path,
              "rays_traced": int(gtr.tracer.stats.rays), "seconds": time.perf_counter() - t0}
    rec_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(rec_path, json.dumps(record))
    return record


def _jsonable(d):
    return json.loads(json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


# ------------------------------------------------------------------------------ runners
def _local_runner(out, recipe, todo, workers, assets, threads, progress):
    if workers <= 1:
        for i in todo:
            progress(build_shard(out, recipe.to_dict(), i, assets, threads))
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    per = threads or max(1, (os.cpu_count() or 1) // workers)
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
        futs = [ex.submit(build_shard, str(out), recipe.to_dict(), i, assets, per) for i in todo]
        for fut in as_completed(futs):
            progress(fut.result())


def _dask_runner(out, recipe, todo, workers, assets, threads, progress, address=None):
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if address is None:
        cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True,
                               dashboard_address=None)
        address = cluster
    per = threads or max(1, (os.cpu_count() or 1) // max(1, workers))
    with Client(address) as client:
        futs = client.map(build_shard, [str(out)] * len(todo), [recipe.to_dict()] * len(todo),
                          todo, [assets] * len(todo), [per] * len(todo), pure=False)
        for fut in as_completed(futs):
            progress(fut.result())
    if cluster is not None:
        cluster.close()


RUNNERS = {"local": _local_runner, "dask": _dask_runner}


def build(recipe: Recipe, out, workers: int = 1, engine: str = "local", assets=None,
          threads=None, quiet: bool = False, shard_limit: int | None = None) -> dict:
    """Build (or resume) a dataset; return the summary. Writes ``OUT/manifest.json`` last."""
    from tqdm import tqdm

    if engine not in RUNNERS:
        raise InputError(f"--engine {engine!r}: expected one of {', '.join(RUNNERS)}")
    if workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    recipe_file = out / "recipe.json"
    if recipe_file.is_file():
        old = json.loads(recipe_file.read_text())
        if old != json.loads(json.dumps(recipe.to_dict())):
            raise InputError(f"{out}: holds a dataset of another recipe ({old.get('name')}); "
                             "use a new --out folder")
    else:
        atomic_write_text(recipe_file, json.dumps(recipe.to_dict(), indent=1))
    all_shards = shards_of(recipe)
    done = {int(p.stem) for p in (out / "shards").glob("*.json")} if (out / "shards").is_dir() \
        else set()
    todo = [s.index for s in all_shards if s.index not in done]
    if shard_limit is not None:
        todo = todo[:shard_limit]
    t0 = time.perf_counter()
    stats = {"pairs": 0, "rays": 0}
    bar = tqdm(total=len(all_shards), initial=len(all_shards) - len(todo) if shard_limit is None
               else len(done), unit="shard", desc=f"dataset {recipe.name}", disable=quiet)

    def progress(record):
        stats["pairs"] += len(record["pairs"])
        stats["rays"] += record["rays_traced"]
        bar.update(1)
        bar.set_postfix(pairs=stats["pairs"])

    RUNNERS[engine](out, recipe, todo, workers, assets, threads, progress)
    bar.close()
    dt = time.perf_counter() - t0
    summary = {"pairs_built": stats["pairs"], "seconds": dt,
               "pairs_per_hour": stats["pairs"] / dt * 3600 if dt > 0 else 0.0,
               "rays_per_second": stats["rays"] / dt if dt > 0 else 0.0,
               "engine": engine, "workers": workers}
    records = [json.loads(p.read_text()) for p in sorted((out / "shards").glob("*.json"))]
    if len(records) == len(all_shards):
        write_manifest(out, recipe, records, summary)
        summary["manifest"] = str(out / "manifest.json")
    summary["pairs_total"] = sum(len(r["pairs"]) for r in records)
    summary["shards_done"] = len(records)
    summary["shards_total"] = len(all_shards)
    return summary


def write_manifest(out: Path, recipe: Recipe, records: list, summary: dict) -> None:
    scenes = {}
    for r in records:
        scenes.setdefault(r["scene"], {"name": r["scene"], "split": r["split"],
                                       "radius": r["radius"], "info": r["scene_info"],
                                       "n_triangles": r["n_triangles"]})
    train = sorted(n for n, s in scenes.items() if s["split"] == "train")
    val = sorted(n for n, s in scenes.items() if s["split"] == "val")
    test = sorted(n for n, s in scenes.items() if s["split"] == "test")
    assert not set(train) & set(val)
    pairs = [p for r in sorted(records, key=lambda r: r["shard"]) for p in r["pairs"]]
    split = {"train": train, "val": val}
    if test:
        split["test"] = test        # only when present: older manifests stay identical
    manifest = {"version": MANIFEST_VERSION, "recipe": recipe.to_dict(),
                "split": split, "scenes": list(scenes.values()),
                "pairs": pairs,
                "build_seconds_total": sum(r["seconds"] for r in records),
                "last_run": summary}
    atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=1))


def load_manifest(folder) -> dict:
    p = Path(folder) / "manifest.json"
    if not p.is_file():
        raise InputError(f"{folder}: no manifest.json (build the dataset first, or it is "
                         "still incomplete)")
    try:
        m = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}: not valid JSON ({exc.msg})") from None
    if m.get("version") != MANIFEST_VERSION:
        raise InputError(f"{p}: manifest version {m.get('version')!r}, expected "
                         f"{MANIFEST_VERSION}")
    return m
