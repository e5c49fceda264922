"""The frozen network as a small dataclass IR: tensors, ops, and where each op's weights live.

Ops (``KNOWN_OPS``):

* ``input``      — features from depth/normal: d/R clamped to [0, clamp] and scaled, or with
                   ``depth_encoding: "log"`` log2 of d/R clamped to [1/clamp, clamp], scaled;
                   sanitised unit normal; background → (far·scale, 0, 0, 0), far = clamp (log:
                   log2 clamp). Output: 4 channels at level 0.
* ``prior``      — (models with a classical AO prior) the host's classical AO of ``params.spec``
                   (:mod:`deepao.engine.prior`), clamped to [0, 1]; 1 on background, where it
                   is not finite and in the padding. Output: 1 channel at level 0. Such a
                   model's first conv reads concat(input, prior) and its head
                   concat(last up level, prior).
* ``conv3x3``    — zero-padded 3×3 conv (stride 1) with bias (BatchNorm already folded).
* ``conv1x1``    — 1×1 conv with bias.
* ``leaky_relu`` — max(x, slope·x).
* ``avgpool2``   — 2×2 average pooling (level + 1).
* ``upsample2``  — bilinear ×2 (align_corners=False, edge-clamped as PyTorch) (level − 1).
* ``concat``     — channel concatenation; never materialised (consumers bind every part).
* ``sigmoid``    — 1/(1+e^−x).
* ``clamp01``    — min(max(x, 0), 1).
* ``output``     — AO = 1 where the input pixel is background, else the value; crop to the
                   image size.

Tensor sizes are expressed by ``level``: a level-k tensor is (padded size) / 2^k, where the
padded size is the input rounded up to a multiple of ``2**levels``.

Weights of a conv are packed for a consumer that keeps tensors as groups of 4 channels (RGBA):
``mat4`` blocks ordered [tap][out-group][in-group], each column-major so that
``acc[og] += W * x[ig]`` (column c holds the weights from input lane c), then one ``vec4`` bias
per out-group. The input groups follow the op's input layout (for a concat: every group of the
first part, then every group of the second; a part's last group is zero-padded).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

KNOWN_OPS = ("input", "prior", "conv3x3", "conv1x1", "leaky_relu", "avgpool2", "upsample2",
             "concat", "sigmoid", "clamp01", "output")
SQUASH_OPS = ("sigmoid", "clamp01")
DEPTH_ENCODINGS = ("linear", "log")     # how ``input`` encodes d/R (``norm["depth_encoding"]``)


@dataclass
class Tensor:
    name: str
    channels: int
    level: int

    @property
    def groups(self) -> int:
        return (self.channels + 3) // 4


@dataclass
class Op:
    kind: str
    inputs: list
    output: str
    params: dict = field(default_factory=dict)
    # conv only: offsets/counts in vec4 units into the weight blob
    weight_offset: int = 0
    weight_vec4s: int = 0

    @property
    def taps(self) -> int:
        """Kernel taps of a conv: 9 for a 3×3, 1 for a 1×1."""
        return 9 if self.kind == "conv3x3" else 1


@dataclass
class Graph:
    tensors: dict            # name -> Tensor
    ops: list                # topologically ordered
    levels: int
    norm: dict               # depth_clamp, depth_scale, depth_encoding (absent: "linear")

    @property
    def multiple(self) -> int:
        return 2 ** self.levels

    def tensor(self, name) -> Tensor:
        return self.tensors[name]

    def producer(self, name) -> Op:
        for op in self.ops:
            if op.output == name:
                return op
        raise KeyError(name)

    def consumers(self, name) -> list:
        return [op for op in self.ops if name in op.inputs]

    def parts(self, name) -> list:
        """The tensors that make up ``name`` (a concat is its parts, recursively)."""
        op = self.producer(name)
        if op.kind == "concat":
            return [p for i in op.inputs for p in self.parts(i)]
        return [name]

    def input_groups(self, op: Op) -> int:
        return sum(self.tensors[p].groups for i in op.inputs for p in self.parts(i))

    def macs_per_pixel(self) -> float:
        """Multiply-adds of the convs per full-resolution pixel, on the true channel counts
        (a conv at level L runs on 1/4^L of the pixels)."""
        total = 0.0
        for op in self.ops:
            if op.kind in ("conv3x3", "conv1x1"):
                cin = sum(self.tensors[p].channels for i in op.inputs for p in self.parts(i))
                out = self.tensors[op.output]
                total += op.taps * cin * out.channels / 4 ** out.level
        return total

    def to_dict(self) -> dict:
        return {"levels": self.levels, "norm": dict(self.norm),
                "tensors": [asdict(t) for t in self.tensors.values()],
                "ops": [asdict(o) for o in self.ops]}

    @classmethod
    def from_dict(cls, d: dict) -> "Graph":
        tensors = {t["name"]: Tensor(**t) for t in d["tensors"]}
        ops = [Op(**o) for o in d["ops"]]
        return cls(tensors, ops, int(d["levels"]), dict(d["norm"]))

    def validate(self, where: str = "graph") -> None:
        """Structural checks; raises ValueError naming the op at fault."""
        seen = set()
        for i, op in enumerate(self.ops):
            if op.kind not in KNOWN_OPS:
                raise ValueError(f"{where}: op {i} has unknown kind {op.kind!r}; this runtime "
                                 f"knows {', '.join(KNOWN_OPS)}")
            for name in op.inputs:
                if name not in seen:
                    raise ValueError(f"{where}: op {i} ({op.kind}) reads {name!r} before it "
                                     "is produced")
            if op.output not in self.tensors:
                raise ValueError(f"{where}: op {i} ({op.kind}) writes unknown tensor "
                                 f"{op.output!r}")
            seen.add(op.output)
        for t in self.tensors.values():
            if not (0 < t.channels <= 4096) or not (0 <= t.level <= 16):
                raise ValueError(f"{where}: tensor {t.name!r} has an unsupported shape "
                                 f"(channels {t.channels}, level {t.level})")
        if not self.ops or self.ops[0].kind != "input" or self.ops[-1].kind != "output":
            raise ValueError(f"{where}: a graph starts with 'input' and ends with 'output'")
        enc = self.norm.get("depth_encoding", "linear")
        if enc not in DEPTH_ENCODINGS:
            raise ValueError(f"{where}: depth_encoding {enc!r} is not one of "
                             f"{', '.join(DEPTH_ENCODINGS)}")
        priors = [op for op in self.ops if op.kind == "prior"]
        if len(priors) > 1 or any(self.tensors[op.output].channels != 1
                                  or self.tensors[op.output].level != 0 for op in priors):
            raise ValueError(f"{where}: at most one 'prior' op, with 1 channel at level 0")
        for op in priors:       # an InputError is a ValueError
            from deepao.engine.prior import resolve
            resolve(op.params.get("spec"), f"{where}: prior op")

    @property
    def prior_spec(self) -> dict | None:
        """The classical AO prior a host renders for this model (None: none)."""
        for op in self.ops:
            if op.kind == "prior":
                return dict(op.params["spec"])
        return None
