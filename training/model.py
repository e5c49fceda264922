"""The DeepAO U-Net (Zhang et al. 2020) as a configurable PyTorch module.

Default config (the paper's): four down levels of 3×3 conv (stride 1, zero padding) +
LeakyReLU(0.01) with 4, 8, 16, 32 channels, each followed by 2×2 average pooling; per up level
a bilinear ×2 upsample, concatenation with the skip of that resolution, a 3×3 conv halving the
channels coming up from below (16, 8, 4, 2; ``up_widths`` sets other counts), BatchNorm and
LeakyReLU; a final 1×1 conv to one channel, clamped to [0, 1] (``output="clamp"``, default)
or squashed by a sigmoid (``output="sigmoid"``). The clamp lets the many fully open pixels
(AO = 1) be reached exactly; with a sigmoid they sit in its saturated tail, where lr 1e-4
moves the output very slowly (we measured a −0.08 bias after 10 epochs).

Input normalisation is part of the model (:class:`InputNorm`): depth is divided by the AO
radius R, clamped to ``depth_clamp`` and scaled by ``depth_scale`` (``depth_encoding="log"``:
log2 of d/R, clamped to [1/``depth_clamp``, ``depth_clamp``], scaled), so one model serves
scenes of any scale (scaling a scene and R together leaves the input unchanged). Background pixels
(depth 0, denormal or non-finite) are handled explicitly: they get the "far" depth value and a zero
normal, and the output there is forced to 1. Non-finite or zero normals are sanitised to 0.

Any input size works: the input is padded at the bottom/right with background to a multiple of
2^depth and the output cropped back.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from deepao.engine.graph import DEPTH_ENCODINGS
from deepao.engine.inference.reference import (  # one definition each
    FLT_MIN, background_depth_feature, padded_size)

from .distributed import BatchNorm2d


@dataclass
class UNetConfig:
    widths: tuple = (4, 8, 16, 32)
    slope: float = 0.01
    depth_clamp: float = 32.0       # d/R is clamped here (also the background value)
    depth_scale: float = 0.25       # then multiplied by this
    # "linear": the feature is (d/R) · depth_scale; "log": log2(d/R) · depth_scale, d/R first
    # clamped to [1 / depth_clamp, depth_clamp] (depth differences become relative ones)
    depth_encoding: str = "linear"
    batchnorm: bool = True
    bn_eps: float = 1e-5
    output: str = "clamp"           # "clamp" (to [0, 1]) or "sigmoid"
    # output channels of the up convs, deepest level first; None: each up conv halves the
    # channels coming up from below (the paper's rule: 16, 8, 4, 2 for the default widths)
    up_widths: tuple | None = None
    # a classical AO prior (deepao.engine.prior spec, e.g. {"method": "gtao", "preset": "low"};
    # resolved to every setting, calibrated values included): a fifth input, and added at the
    # head through a learned 1×1 weight that starts at 1 (the network learns a correction)
    prior: dict | None = None

    def __post_init__(self):
        self.widths = tuple(int(w) for w in self.widths)
        if not self.widths or any(w < 1 for w in self.widths):
            raise ValueError(f"widths must be positive, got {self.widths}")
        if self.up_widths is not None:
            self.up_widths = tuple(int(w) for w in self.up_widths)
            if len(self.up_widths) != len(self.widths) or any(w < 1 for w in self.up_widths):
                raise ValueError(f"up_widths must be {len(self.widths)} positive channel counts "
                                 f"(one per level, deepest first), got {self.up_widths}")
        if self.depth_encoding not in DEPTH_ENCODINGS:
            raise ValueError(f"depth_encoding must be one of {', '.join(DEPTH_ENCODINGS)}, "
                             f"got {self.depth_encoding!r}")
        if self.output not in ("clamp", "sigmoid"):
            raise ValueError(f"output must be 'clamp' or 'sigmoid', got {self.output!r}")
        if self.prior is not None:
            from deepao.engine.prior import resolve

            self.prior = resolve(self.prior, "model config: prior")

    @property
    def levels(self) -> int:
        return len(self.widths)

    @property
    def multiple(self) -> int:
        return 2 ** self.levels

    def to_dict(self) -> dict:
        d = asdict(self)
        d["widths"] = list(self.widths)
        if self.up_widths is None:
            del d["up_widths"]      # files from before the field existed stay byte-identical
        else:
            d["up_widths"] = list(self.up_widths)
        if self.depth_encoding == "linear":
            del d["depth_encoding"]  # likewise
        if self.prior is None:
            del d["prior"]          # likewise
        else:
            d["prior"] = dict(self.prior)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "UNetConfig":
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown UNetConfig field(s): {', '.join(sorted(unknown))}")
        return cls(**d)



def normalise_inputs(depth: torch.Tensor, normal: torch.Tensor, radius: torch.Tensor,
                     cfg: UNetConfig):
    """(N,1,H,W) depth, (N,3,H,W) normal, (N,) radius → (N,4,H,W) features and (N,1,H,W) mask."""
    r = radius.reshape(-1, 1, 1, 1).to(depth.dtype)
    # geometry = finite depth >= FLT_MIN: GPUs flush denormals to zero, so a denormal depth
    # is background on every backend
    finite = torch.isfinite(depth) & (depth >= FLT_MIN)
    nrm_ok = torch.isfinite(normal).all(dim=1, keepdim=True)
    n = torch.where(nrm_ok, normal, torch.zeros_like(normal))
    ln = torch.sqrt((n * n).sum(dim=1, keepdim=True))
    good_n = ln > 1e-12
    n = torch.where(good_n, n / torch.where(good_n, ln, torch.ones_like(ln)), torch.zeros_like(n))
    mask = finite
    d = torch.where(mask, depth / r, torch.full_like(depth, cfg.depth_clamp))
    if cfg.depth_encoding == "log":
        d = torch.log2(torch.clamp(d, 1.0 / cfg.depth_clamp, cfg.depth_clamp)) * cfg.depth_scale
    else:
        d = torch.clamp(d, 0.0, cfg.depth_clamp) * cfg.depth_scale
    n = torch.where(mask, n, torch.zeros_like(n))
    return torch.cat([d, n], dim=1), mask


def normalise_prior(prior: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(N,1,H,W) classical AO → the network's prior channel: clamped to [0, 1], 1 on background
    and where it is not finite."""
    ok = mask & torch.isfinite(prior)
    return torch.where(ok, torch.clamp(torch.where(ok, prior, torch.ones_like(prior)), 0.0, 1.0),
                       torch.ones_like(prior))


def conv1x1(x: torch.Tensor, conv: nn.Conv2d) -> torch.Tensor:
    """``conv(x)`` for a 1×1 conv, as a channel contraction: the same sums, but CPU conv
    kernels are slow for a few channels (the head's backward pass took a fifth of a training
    step)."""
    w = conv.weight.view(conv.out_channels, conv.in_channels)
    return torch.einsum("oc,nchw->nohw", w, x) + conv.bias.view(1, -1, 1, 1)


class DeepAO(nn.Module):
    def __init__(self, cfg: UNetConfig | None = None):
        super().__init__()
        self.cfg = cfg or UNetConfig()
        w = self.cfg.widths
        self.down = nn.ModuleList()
        n_prior = 1 if self.cfg.prior is not None else 0
        c_in = 4 + n_prior
        for c in w:
            self.down.append(nn.Conv2d(c_in, c, 3, padding=1))
            c_in = c
        self.up = nn.ModuleList()
        self.bn = nn.ModuleList()
        x_ch = w[-1]
        for i, k in enumerate(reversed(range(len(w)))):
            out = max(1, x_ch // 2) if self.cfg.up_widths is None else self.cfg.up_widths[i]
            self.up.append(nn.Conv2d(x_ch + w[k], out, 3, padding=1))
            self.bn.append(BatchNorm2d(out, eps=self.cfg.bn_eps) if self.cfg.batchnorm
                           else nn.Identity())
            x_ch = out
        self.head = nn.Conv2d(x_ch + n_prior, 1, 1)
        if n_prior:
            # start as the prior plus a small learned correction
            nn.init.normal_(self.head.weight, 0.0, 1e-3)
            with torch.no_grad():
                self.head.weight[0, -1] = 1.0
            nn.init.constant_(self.head.bias, 0.0)
        else:
            # start near typical AO: most pixels are nearly open
            nn.init.constant_(self.head.bias, 2.0 if self.cfg.output == "sigmoid" else 0.9)
        # focal length in pixels of the training images, set by load_model from the file's
        # dataset recipe (None: unknown); see deepao.engine.footprint
        self.train_focal_px: float | None = None

    def forward_features(self, x: torch.Tensor) -> torch.Tensor:
        """Network on normalised features whose size is a multiple of ``cfg.multiple`` (with a
        prior, its channel is the fifth and also feeds the head)."""
        s = self.cfg.slope
        prior = x[:, 4:5] if self.cfg.prior is not None else None
        skips = []
        for conv in self.down:
            x = F.leaky_relu(conv(x), s)
            skips.append(x)
            x = F.avg_pool2d(x, 2)
        for conv, bn, skip in zip(self.up, self.bn, reversed(skips)):
            x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
            x = F.leaky_relu(bn(conv(torch.cat([x, skip], dim=1))), s)
        if prior is not None:
            x = torch.cat([x, prior], dim=1)
        y = conv1x1(x, self.head)
        return torch.sigmoid(y) if self.cfg.output == "sigmoid" else torch.clamp(y, 0.0, 1.0)

    def forward(self, depth, normal, radius, prior=None, turns: int = 1):
        """AO for (N,1,H,W) depth, (N,3,H,W) normal and (N,) radius; (N,1,H,W) in [0, 1].

        ``prior``: (N,1,H,W) classical AO of the model's ``cfg.prior`` spec (required by a
        prior model, rejected by others). ``turns=2``: the mean of this AO and the AO of the
        view mirrored left to right (normals' x negated, the prior mirrored), mirrored back —
        what the GLSL runtime runs for ``AOSettings.turns = 2``."""
        from deepao.engine.ao_settings import check_turns

        check_turns(turns)
        if turns == 2:
            from .data import turn, unturn
            mirror = 4      # the square's horizontal flip (data.turn's symmetry 4)
            d, n, p = turn(depth, normal, prior, mirror)
            second = unturn(self.forward(d, n, radius, p), mirror)
            return 0.5 * (self.forward(depth, normal, radius, prior) + second)
        x, mask = self.features(depth, normal, radius, prior)
        h, w = depth.shape[-2:]
        y = self.forward_features(x)[..., :h, :w]
        return torch.where(mask, y, torch.ones_like(y))

    def features(self, depth, normal, radius, prior=None):
        """The normalised (N,C,H',W') features :meth:`forward` runs the network on, padded
        with background to a multiple of ``cfg.multiple``, and the (N,1,H,W) geometry mask."""
        from deepao.engine.errors import InputError
        from deepao.engine.prior import check_given

        check_given(self.cfg.prior, prior is not None)
        x, mask = normalise_inputs(depth, normal, radius, self.cfg)
        if prior is not None:
            if prior.shape != depth.shape:
                raise InputError(f"prior is {tuple(prior.shape)}, depth {tuple(depth.shape)}: "
                                 "they must match")
            x = torch.cat([x, normalise_prior(prior.to(x.dtype), mask)], dim=1)
        h, w = x.shape[-2:]
        m = self.cfg.multiple
        ph, pw = (n - k for n, k in zip(padded_size(h, w, m), (h, w)))
        if ph or pw:
            bg = torch.zeros(x.shape[0], x.shape[1], h + ph, w + pw, dtype=x.dtype,
                             device=x.device)
            bg[:, 0] = background_depth_feature(self.cfg.depth_clamp, self.cfg.depth_scale,
                                                self.cfg.depth_encoding)
            bg[:, 4:] = 1.0     # the prior's background value
            bg[:, :, :h, :w] = x
            x = bg
        return x, mask

    def n_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def widened_state(src: "DeepAO", cfg: UNetConfig) -> dict:
    """The state dict of a network of ``cfg`` that computes what ``src`` computes, when ``cfg``
    differs from ``src``'s config only by wider levels (``widths`` / ``up_widths`` each at
    least ``src``'s, the same number of levels): ``src``'s weights in place, every new
    channel with ``DeepAO(cfg)``'s fresh incoming weights and zero weight wherever it is read,
    so it changes no output until training moves those weights (a function-preserving
    widening, as Net2Net's). ValueError where the configs differ otherwise."""
    have, want = src.cfg.to_dict(), cfg.to_dict()
    old_up = src.cfg.up_widths or tuple(m.out_channels for m in src.up)
    rest = ("widths", "up_widths", "prior")
    if {k: v for k, v in have.items() if k not in rest} != \
            {k: v for k, v in want.items() if k not in rest} or \
            have.get("prior") != want.get("prior") or len(cfg.widths) != len(src.cfg.widths):
        raise ValueError("only the widths of the same levels may differ")
    dst = DeepAO(cfg)
    new_up = tuple(m.out_channels for m in dst.up)
    if any(a < b for a, b in zip(cfg.widths, src.cfg.widths)) or \
            any(a < b for a, b in zip(new_up, old_up)):
        raise ValueError(f"widths {cfg.widths} / up {new_up} are narrower than the init's "
                         f"{src.cfg.widths} / {old_up}")
    sd = {k: v.clone() for k, v in dst.state_dict().items()}
    old = src.state_dict()
    n_prior = 1 if cfg.prior is not None else 0
    _place(sd, old, "down.0", list(range(4 + n_prior)))
    for k in range(1, len(cfg.widths)):
        _place(sd, old, f"down.{k}", list(range(src.cfg.widths[k - 1])))
    x_old, x_new = src.cfg.widths[-1], cfg.widths[-1]
    for i, k in enumerate(reversed(range(len(cfg.widths)))):
        _place(sd, old, f"up.{i}",
               list(range(x_old)) + [x_new + j for j in range(src.cfg.widths[k])])
        _place_bn(sd, old, i)
        x_old, x_new = old_up[i], new_up[i]
    _place(sd, old, "head", list(range(x_old)) + [x_new + j for j in range(n_prior)])
    return sd


def _place(sd: dict, old: dict, name: str, in_map: list, old_name: str | None = None) -> None:
    """Copy conv ``old_name``'s (default ``name``) weights from ``old`` into conv ``name`` of
    ``sd``, its input column c going to ``in_map[c]``; zero every other input of the old
    outputs, and every input column that no old one maps to for the new outputs (a new channel
    is read with zero weight)."""
    old_name = old_name or name
    w_old, w = old[old_name + ".weight"], sd[name + ".weight"]
    o_old = w_old.shape[0]
    cols = torch.tensor(in_map)
    new_cols = torch.ones(w.shape[1], dtype=torch.bool)
    new_cols[cols] = False
    w[:o_old] = 0.0
    w[:o_old, cols] = w_old
    w[:, new_cols] = 0.0
    sd[name + ".bias"][:o_old] = old[old_name + ".bias"]


def _place_bn(sd: dict, old: dict, i: int, old_i: int | None = None) -> None:
    """BatchNorm ``old_i``'s (default ``i``) running statistics and affine terms from ``old``
    into the first channels of BatchNorm ``i`` of ``sd`` (none without BatchNorm)."""
    old_i = i if old_i is None else old_i
    for key in (k for k in old if k.startswith(f"bn.{old_i}.")):
        new = f"bn.{i}." + key.split(".", 2)[2]
        if old[key].dim():
            sd[new][:old[key].shape[0]] = old[key]
        else:
            sd[new] = old[key].clone()


def deepened_state(src: "DeepAO", cfg: UNetConfig, x: torch.Tensor) -> dict:
    """The state dict of a network of ``cfg`` that computes nearly what ``src`` computes, when
    ``cfg`` is ``src``'s config with one more, coarser level: the same ``widths`` and up convs
    with one width appended (at least ``src``'s deepest, c) and one up conv put first (at
    least c wide). ``x``: a batch of ``src``'s normalised features (:meth:`DeepAO.features`),
    whose statistics set the new level's BatchNorm.

    The new level passes ``src``'s pooled bottleneck through: its down conv's first c
    channels copy their input (centre tap 1), and its up conv's first c outputs copy those
    skip lanes, with BatchNorm's scale and shift set to the channels' mean and spread on
    ``x`` so that it is the identity there (exactly in eval mode, nearly in training mode,
    where a batch's statistics replace the population's). Every other new weight is fresh and
    read with zero weight, so the coarser level changes the output only as training moves
    those weights. Not exact where the bottleneck is negative: the copy passes a LeakyReLU a
    second time, which scales those (already leaky, small) values by the slope again.
    ValueError where the configs differ otherwise."""
    L, c = len(src.cfg.widths), src.cfg.widths[-1]
    have, want = src.cfg.to_dict(), cfg.to_dict()
    old_up = tuple(m.out_channels for m in src.up)
    rest = ("widths", "up_widths")
    if {k: v for k, v in have.items() if k not in rest} != \
            {k: v for k, v in want.items() if k not in rest} or \
            len(cfg.widths) != L + 1 or tuple(cfg.widths[:L]) != tuple(src.cfg.widths):
        raise ValueError(f"a deepened model keeps the init's widths {list(src.cfg.widths)} "
                         "and config and adds one coarser level")
    dst = DeepAO(cfg)
    new_up = tuple(m.out_channels for m in dst.up)
    if new_up[1:] != old_up or cfg.widths[L] < c or new_up[0] < c:
        raise ValueError(f"up convs {list(new_up)} must be one of at least {c} channels "
                         f"followed by the init's {list(old_up)}, and the new level at least "
                         f"{c} wide")
    sd = {k: v.clone() for k, v in dst.state_dict().items()}
    old = src.state_dict()
    for k in range(L):
        _place(sd, old, f"down.{k}", list(range(old[f"down.{k}.weight"].shape[1])))
    eye = torch.arange(c)
    w, b = sd[f"down.{L}.weight"], sd[f"down.{L}.bias"]
    w[:c] = 0.0
    w[eye, eye, 1, 1] = 1.0
    b[:c] = 0.0
    W = cfg.widths[L]
    w, b = sd["up.0.weight"], sd["up.0.bias"]
    w[:c] = 0.0
    w[eye, W + eye, 1, 1] = 1.0                 # the skip lanes follow the upsampled ones
    b[:c] = 0.0
    s = src.cfg.slope
    with torch.no_grad():                       # src's pooled bottleneck on x
        h = x
        for conv in src.down:
            h = F.avg_pool2d(F.leaky_relu(conv(h), s), 2)
        z = F.leaky_relu(h, s)                  # the new level's skip lanes, copied
    mean = z.mean(dim=(0, 2, 3))
    var = z.var(dim=(0, 2, 3), unbiased=False)
    if cfg.batchnorm:
        sd["bn.0.weight"][:c] = torch.sqrt(var + cfg.bn_eps)
        sd["bn.0.bias"][:c] = mean
        sd["bn.0.running_mean"][:c] = mean
        sd["bn.0.running_var"][:c] = var
    for i in range(L):          # src's up convs one place later; the first reads U0 lanes
        x_old, x_new = (c, new_up[0]) if i == 0 else (old_up[i - 1],) * 2
        skips = old[f"up.{i}.weight"].shape[1] - x_old
        _place(sd, old, f"up.{i + 1}",
               list(range(x_old)) + [x_new + j for j in range(skips)], f"up.{i}")
        _place_bn(sd, old, i + 1, i)
    _place(sd, old, "head", list(range(old["head.weight"].shape[1])))
    return sd


def receptive_radius(cfg: UNetConfig) -> int:
    """How far (full-resolution pixels) from an output pixel the network's inputs reach it:
    the support of its receptive field along a row, from every conv, pool and upsample the
    architecture has. The network cannot see an occluder further away than this, so for an
    AO radius R whose footprint (R in pixels) is larger, a network without a classical prior
    (which marches to R) has nothing to go on.

    Measured, not derived: the gradient of one output pixel with respect to the inputs, on a
    copy of the network whose weights are all positive (no term can cancel another) on a
    strip wide enough for any reach."""
    net = DeepAO(cfg).double().eval()
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, nn.Conv2d):
                m.weight.fill_(0.5 / (m.in_channels * m.kernel_size[0] * m.kernel_size[1]))
                m.bias.zero_()
    c_in = net.down[0].in_channels
    h, w = 2 * cfg.multiple, 16 * cfg.multiple
    x = torch.full((1, c_in, h, w), 0.5, dtype=torch.float64, requires_grad=True)
    cy, cx = h // 2, w // 2
    net.forward_features(x)[0, 0, cy, cx].backward()
    cols = torch.nonzero(x.grad[0].abs().sum(dim=(0, 1)) > 0).flatten()
    if cols.min().item() == 0 or cols.max().item() == w - 1:
        raise RuntimeError(f"receptive field reaches the {w}-pixel strip's edge: widen it")
    return int(max(cx - cols.min().item(), cols.max().item() - cx))


def save_model(path, model: DeepAO, extra: dict | None = None) -> None:
    """Write a checkpoint-style model file atomically (state dict + config + extra)."""
    from deepao.engine.atomic import atomic_target

    with atomic_target(path) as tmp:
        torch.save({"config": model.cfg.to_dict(), "state_dict": model.state_dict(),
                    "extra": extra or {}}, tmp)


def load_model(path) -> DeepAO:
    from pathlib import Path

    from deepao.engine.errors import InputError
    from deepao.engine.footprint import recorded_focal_px, train_focal_px

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: model file does not exist")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        model = DeepAO(UNetConfig.from_dict(blob["config"]))
        model.load_state_dict(blob["model"] if "model" in blob else blob["state_dict"])
        extra = blob.get("extra") or {}
        # set by a footprint_ref_px run, else the recipe's
        model.train_focal_px = recorded_focal_px(extra.get("train_focal_px")) or \
            train_focal_px(extra.get("dataset_recipe"))
    except Exception as exc:  # torch raises many types for damaged files
        raise InputError(f"{path}: not a DeepAO model file ({type(exc).__name__}: {exc})") \
            from None
    model.eval()
    return model
