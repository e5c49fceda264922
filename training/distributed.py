"""Data-parallel training with ``torch.distributed`` (``torchrun --nproc_per_node N``).

Every process draws the same global batch (the same seeded crops, flips and rotations) and
trains on its contiguous share of it; gradients are averaged across processes after each
backward pass, and BatchNorm uses the statistics of the *global* batch (:class:`BatchNorm2d`
all-reduces them, differentiably), so N processes follow the same trajectory as one process
with the same global batch up to floating-point summation order. Works with the gloo
backend on CPU (torch's ``SyncBatchNorm`` is GPU-only) and NCCL on CUDA.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.nn as nn

from deepao.engine.errors import InputError

DEVICES = ("auto", "cpu", "cuda")


def resolve_device(name: str) -> torch.device:
    """``auto``: CUDA when present, else the CPU; ``cuda`` without a GPU is an error."""
    if name not in DEVICES:
        raise InputError(f"--device {name!r}: expected one of {', '.join(DEVICES)}")
    if name == "cuda" and not torch.cuda.is_available():
        raise InputError("--device cuda: no CUDA device is available to torch here "
                         "(use --device cpu or auto)")
    if name == "cpu" or (name == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    local = int(os.environ.get("LOCAL_RANK", "0"))
    return torch.device("cuda", local % torch.cuda.device_count())


@dataclass
class World:
    rank: int = 0
    size: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0

    def share(self, n: int) -> slice:
        """This process's contiguous share of a global batch of ``n`` samples."""
        if n % self.size:
            raise InputError(f"global batch {n} does not split evenly over {self.size} "
                             "processes: choose a batch that is a multiple of --nproc_per_node")
        k = n // self.size
        return slice(self.rank * k, (self.rank + 1) * k)


def init_world(device: torch.device) -> World:
    """Join the process group torchrun set up (WORLD_SIZE > 1), else a world of one."""
    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size <= 1:
        return World()
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return World(dist.get_rank(), dist.get_world_size())


def active() -> bool:
    import torch.distributed as dist

    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def barrier() -> None:
    """Wait for every process (nothing in a world of one)."""
    if active():
        import torch.distributed as dist

        dist.barrier()


def average_gradients(params) -> None:
    """All-reduce and average the gradients of ``params`` in one flat bucket."""
    import torch.distributed as dist

    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat)
    flat /= dist.get_world_size()
    o = 0
    for g in grads:
        g.copy_(flat[o:o + g.numel()].view_as(g))
        o += g.numel()


def broadcast_state(module: nn.Module) -> None:
    """Rank 0's parameters and buffers to every process (the same start everywhere)."""
    import torch.distributed as dist

    for t in list(module.parameters()) + list(module.buffers()):
        dist.broadcast(t.data, 0)


class BatchNorm2d(nn.BatchNorm2d):
    """``nn.BatchNorm2d`` (same parameters, buffers and state dict) whose training-mode
    statistics are those of the global batch when several processes train together. In one
    process it *is* ``nn.BatchNorm2d``."""

    def forward(self, x):
        if not (self.training and active()):
            return super().forward(x)
        from torch.distributed.nn.functional import all_reduce

        n = torch.tensor(float(x.shape[0] * x.shape[2] * x.shape[3]), dtype=x.dtype)
        count = all_reduce(n.detach())
        mean = all_reduce(x.sum((0, 2, 3))) / count
        xc = x - mean[None, :, None, None]
        var = all_reduce((xc * xc).sum((0, 2, 3))) / count          # biased, as BN normalises
        if self.track_running_stats:
            with torch.no_grad():
                m = self.momentum if self.momentum is not None else 0.1
                self.num_batches_tracked += 1
                self.running_mean.mul_(1 - m).add_(m * mean.detach())
                self.running_var.mul_(1 - m).add_(m * var.detach() * count / (count - 1))
        y = xc * torch.rsqrt(var + self.eps)[None, :, None, None]
        return y * self.weight[None, :, None, None] + self.bias[None, :, None, None]

