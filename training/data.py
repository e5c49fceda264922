"""Training data: pairs from a built dataset, held in memory, with augmentation.

Augmentation keeps normals consistent: a horizontal flip negates the normal's x component,
a vertical flip its y component; a 90° rotation turns (x, y) into (−y, x). Random crops keep
the full-resolution pixel footprint (no resampling).
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import torch

from deepao.engine import exr
from deepao.engine.camera import Camera
from deepao.engine.footprint import net_radius

from .dataset import load_manifest, rot90


def flip(depth, normal, ao, horizontal: bool):
    """Flip (…,H,W) arrays; normal is (…,3,H,W). Returns new arrays."""
    axis = -1 if horizontal else -2
    comp = 0 if horizontal else 1
    n = np.flip(normal, axis).copy()
    n[..., comp, :, :] *= -1
    return np.flip(depth, axis).copy(), n, np.flip(ao, axis).copy()


def turn(depth, normal, other, t: int):
    """Torch (N,C,H,W) tensors through symmetry ``t`` of the square (0–7: a horizontal flip
    where ``t`` ≥ 4, then ``t`` mod 4 quarter turns counter-clockwise), the normals turned
    with the image as :func:`flip` and :func:`rot90` turn arrays; ``other`` (AO, a prior;
    may be None) moves with the image. :func:`unturn` takes an image back."""
    if not 0 <= t < 8:
        raise ValueError(f"t must be 0..7, got {t}")
    out = [depth, normal, other]
    if t >= 4:
        out = [None if x is None else x.flip(-1) for x in out]
        out[1] = out[1] * torch.tensor([-1.0, 1.0, 1.0], dtype=normal.dtype,
                                       device=normal.device).view(1, 3, 1, 1)
    k = t % 4
    if k:
        out = [None if x is None else torch.rot90(x, k, (-2, -1)) for x in out]
        x, y = out[1][:, 0], out[1][:, 1]
        for _ in range(k):
            x, y = -y, x
        out[1] = torch.stack([x, y, out[1][:, 2]], dim=1)
    return tuple(None if x is None else x.contiguous() for x in out)


def unturn(image, t: int):
    """An (N,C,H,W) image tensor turned by :func:`turn`'s symmetry ``t``, taken back."""
    k = t % 4
    if k:
        image = torch.rot90(image, -k, (-2, -1))
    return image.flip(-1) if t >= 4 else image


class PairSet:
    """All pairs of one split in memory: depth (N,1,H,W), normal (N,3,H,W), ao (N,1,H,W), R.

    ``footprint_ref_px``: scale each pair's R by (f / footprint_ref_px)^FOOTPRINT_EXPONENT, f
    its focal length in pixels, the rule inference applies (:mod:`deepao.engine.footprint`),
    so a model trained on mixed fields of view (a ``fov_range`` recipe) learns under it.

    ``prior``: a classical AO prior spec (:mod:`deepao.engine.prior`): every pair's prior is
    rendered once here with the GL pass inference uses (from the pair's R as given), held as
    ``self.prior`` (N,1,H,W) and cropped, flipped and rotated with the pair; else None. With
    ``compact`` it is cached beside the arrays (keyed by the pairs, the resolved spec and the
    shader sources), so a resumed or second run does not render it again.

    ``compact``: hold normals, AO and the prior as float16 (depth stays float32), 14 instead
    of 24 bytes a pixel, and read depth, normals and AO from a memory-mapped cache in
    ``DATA/.cache/`` (made once, under a lock, by whichever run comes first), so a 16,000-pair
    256² training split fits in memory and two runs on one dataset share one copy (the page
    cache). Batches are float32 either way.
    """

    def __init__(self, folder, split: str, rotations=(0,), limit: int | None = None,
                 progress: bool = True, footprint_ref_px: float | None = None,
                 prior: dict | None = None, compact: bool = False):
        from tqdm import tqdm

        self.folder = Path(folder)
        m = load_manifest(folder)
        pairs = [p for p in m["pairs"] if p["split"] == split and p["rotation"] in rotations]
        if limit:
            pairs = pairs[:limit]
        if not pairs:
            raise ValueError(f"{folder}: no {split} pairs")
        self.pairs = pairs
        self.radius = np.array([p["radius"] for p in pairs], np.float32)
        if footprint_ref_px:
            self.radius = np.array([net_radius(p["radius"], Camera.of_pair(p).focal_px,
                                               footprint_ref_px) for p in pairs], np.float32)
        if compact:
            self.depth, self.normal, self.ao = _cached_arrays(self.folder, split, pairs,
                                                              progress)
        else:
            self.depth, self.normal, self.ao = _read_arrays(self.folder, split, pairs,
                                                            np.float32, progress)
        self.scene = [p["scene"] for p in pairs]
        self.prior = None
        if prior is not None:
            from deepao.engine.prior import describe, resolve
            from deepao.engine.prior_pass import PriorRenderer

            spec = resolve(prior)

            def render(out):
                pr = PriorRenderer(spec)
                try:
                    for i, p in enumerate(tqdm(pairs, desc=f"prior {describe(spec)} ({split})",
                                               unit="pair", disable=not progress, leave=False)):
                        out[i, 0] = pr.render(self.depth[i, 0],
                                              self.normal[i].transpose(1, 2, 0)
                                              .astype(np.float32), Camera.of_pair(p),
                                              p["radius"])
                finally:
                    pr.release()
            if compact:     # rendered once per dataset, spec and shader sources
                (self.prior,) = _memmapped(self.folder, _prior_cache_stem(split, pairs, spec),
                                           {"prior": (self.ao.shape, np.float16)},
                                           lambda arrs: render(arrs[0]))
            else:
                self.prior = np.zeros(self.ao.shape, self.ao.dtype)
                render(self.prior)

    def __len__(self):
        return len(self.pairs)

    def batch(self, idx, rng: np.random.Generator | None = None, crop: int | None = None,
              candidates: int = 1):
        """Tensors (depth, normal, ao, radius, prior) for indices ``idx``; prior is None
        without one. With ``rng``: random crop, flips and 90° rotations.

        ``candidates`` = 1: one random crop window for the whole batch. ``candidates`` = k > 1:
        each pair draws k windows and keeps the one whose ground truth is most occluded
        (largest sum of 1 − AO), so fewer crops are all open floor and wall."""
        d, n, a = self.depth[idx], _wide(self.normal[idx]), _wide(self.ao[idx])
        if self.prior is not None:      # carried as a second AO channel: moved like the AO
            a = np.concatenate([a, _wide(self.prior[idx])], axis=1)
        if rng is not None:
            if crop and crop < d.shape[-1]:
                h, w = d.shape[-2:]
                if candidates <= 1:
                    y = rng.integers(0, h - crop + 1)
                    x = rng.integers(0, w - crop + 1)
                    d, n, a = (t[..., y:y + crop, x:x + crop] for t in (d, n, a))
                else:
                    ys = rng.integers(0, h - crop + 1, (len(idx), candidates))
                    xs = rng.integers(0, w - crop + 1, (len(idx), candidates))
                    win = []
                    for j in range(len(idx)):
                        occ = [float((1.0 - a[j, 0, y:y + crop, x:x + crop]).sum())
                               for y, x in zip(ys[j], xs[j])]
                        k = int(np.argmax(occ))
                        win.append((ys[j, k], xs[j, k]))
                    d, n, a = (np.stack([t[j, :, y:y + crop, x:x + crop]
                                         for j, (y, x) in enumerate(win)]) for t in (d, n, a))
            if rng.random() < 0.5:
                d, n, a = flip(d, n, a, horizontal=True)
            if rng.random() < 0.5:
                d, n, a = flip(d, n, a, horizontal=False)
            k = int(rng.integers(0, 4))
            if k:
                d, n, a = rot90(d, n, a, k)
        prior = None
        if self.prior is not None:
            a, prior = a[:, :1], torch.from_numpy(np.ascontiguousarray(a[:, 1:]))
        return (torch.from_numpy(np.ascontiguousarray(d)), torch.from_numpy(np.ascontiguousarray(n)),
                torch.from_numpy(np.ascontiguousarray(a)), torch.from_numpy(self.radius[idx]),
                prior)


def _read_arrays(folder: Path, split: str, pairs: list, small, progress: bool, out=None):
    """Depth (float32), normal and AO (``small``) of ``pairs``, into ``out`` arrays if given."""
    from tqdm import tqdm

    d0 = exr.read_depth(folder / pairs[0]["path"] / "depth.exr")
    h, w = d0.shape
    n = len(pairs)
    depth, normal, ao = out or (np.zeros((n, 1, h, w), np.float32),
                                np.zeros((n, 3, h, w), small), np.zeros((n, 1, h, w), small))
    for i, p in enumerate(tqdm(pairs, desc=f"loading {split}", unit="pair",
                               disable=not progress, leave=False)):
        base = folder / p["path"]
        depth[i, 0] = exr.read_depth(base / "depth.exr", shape=(h, w))
        normal[i] = exr.read_normal(base / "normal.exr", shape=(h, w)).transpose(2, 0, 1)
        ao[i, 0] = exr.read_ao(base / "ao.exr", shape=(h, w))
    return depth, normal, ao


CACHE_VERSION = 1


def _cache_key(pairs: list, *extra) -> str:
    import hashlib
    import json
    return hashlib.sha256(json.dumps([CACHE_VERSION, *extra] + [[p["path"], p.get("sha256")]
                                                               for p in pairs]).encode()
                          ).hexdigest()


def _memmapped(folder: Path, stem: str, shapes: dict, fill) -> tuple:
    """Arrays ``{name: (shape, dtype)}`` memory-mapped from ``folder/.cache/<stem>.<name>.npy``;
    the first run fills them (``fill(list of arrays)``) under a lock, the others wait and map
    them. A run that fails while filling removes its temporary files; one killed outright
    (SIGKILL, a machine stopped) leaves them, and the next run that takes the lock removes them
    (a live run holds the lock while its own exist, so under it they are a dead run's)."""
    import fcntl
    import json

    from deepao.engine.atomic import atomic_target, atomic_write_text

    cache = folder / ".cache"
    cache.mkdir(exist_ok=True)
    names = {k: cache / f"{stem}.{k}.npy" for k in shapes}
    done = cache / f"{stem}.json"
    with open(cache / f"{stem}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)        # one run builds; the others wait, then map it
        for left in cache.glob(f".{stem}.*"):   # a killed run's atomic_target temporaries
            if ".tmp" in left.name:
                left.unlink()
        if not done.is_file():
            with contextlib.ExitStack() as stack:
                tmps = [stack.enter_context(atomic_target(names[k])) for k in shapes]
                arrs = [np.lib.format.open_memmap(t, mode="w+", shape=shapes[k][0],
                                                  dtype=shapes[k][1])
                        for t, k in zip(tmps, shapes)]
                fill(arrs)
                for a in arrs:
                    a.flush()
                del arrs
            atomic_write_text(done, json.dumps({"version": CACHE_VERSION, "arrays": list(shapes)}))
    return tuple(np.load(names[k], mmap_mode="r") for k in shapes)


def _cached_arrays(folder: Path, split: str, pairs: list, progress: bool):
    """Memory-mapped (depth f32, normal f16, AO f16) of ``pairs``: read from the EXRs once into
    ``folder/.cache/<split>-<key>.*.npy`` (key: a hash of the pairs' paths and checksums)."""
    h, w = exr.read_depth(folder / pairs[0]["path"] / "depth.exr").shape
    n = len(pairs)
    shapes = {"depth": ((n, 1, h, w), np.float32), "normal": ((n, 3, h, w), np.float16),
              "ao": ((n, 1, h, w), np.float16)}
    return _memmapped(folder, f"{split}-{_cache_key(pairs)[:16]}", shapes,
                      lambda arrs: _read_arrays(folder, split, pairs, None, progress, out=arrs))


def _prior_cache_stem(split: str, pairs: list, spec: dict) -> str:
    """The prior's cache name: the pairs, the resolved spec and the classical passes' shader
    sources (a changed GLSL file renders anew; the network's ``nn_*.glsl``, which no classical
    pass includes, do not count)."""
    import hashlib
    from deepao.engine.shader_source import glsl_dir
    files = [p for p in sorted(glsl_dir().glob("*.glsl")) if not p.name.startswith("nn_")]
    glsl = hashlib.sha256(b"".join(p.read_bytes() for p in files))
    return f"{split}-prior-{_cache_key(pairs, spec, glsl.hexdigest())[:16]}"


def _wide(x: np.ndarray) -> np.ndarray:
    """float16 storage (``compact``) back to float32; other arrays as they are."""
    return x.astype(np.float32) if x.dtype == np.float16 else x
