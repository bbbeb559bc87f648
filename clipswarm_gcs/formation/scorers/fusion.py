"""Inference rewrites of a scorer's image tower: the same function in fewer passes over memory.

A search scores thousands of small drawings a second on a CPU, where a
convolutional tower (the bundled model's, open_clip's ResNets) spends more time
reading and writing activations than multiplying: each batch norm is a pass of
its own. Folded into the convolution before it, a frozen batch norm costs
nothing; in channels-last layout oneDNN's convolutions run without reordering;
and the attention pool that ends a ResNet reads out one token (the mean), so
only that token needs a query and an output projection.
On the bundled model (96 px, 64 drawings a batch, one thread of the 2-core
AMD EPYC) the three together encode 1.7x as many drawings per CPU second as
the model as trained (440 against 255), and a whole race search runs 1.46x as
many evaluations per CPU second; embeddings agree to 1e-5.
Vision transformers have no batch norm and no convolution worth the layout:
they pass through untouched.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from open_clip.modified_resnet import AttentionPool2d
from torch.nn.utils.fusion import fuse_conv_bn_eval


def fold_batch_norms(module: torch.nn.Module) -> int:
    """Fold, in place, every frozen batch norm that follows a convolution in open_clip's ResNet naming
    (`convN` then `bnN`; a `downsample` of pool, conv, norm) into that convolution. Returns how many.

    Only for a model in eval mode that will not train again: the norms' running
    statistics become the convolutions' weights and biases.
    """
    folded = 0
    for sub in module.modules():
        for i in range(1, 4):
            conv, norm = getattr(sub, f"conv{i}", None), getattr(sub, f"bn{i}", None)
            if isinstance(conv, torch.nn.Conv2d) and isinstance(norm, torch.nn.BatchNorm2d):
                setattr(sub, f"conv{i}", fuse_conv_bn_eval(conv, norm))
                setattr(sub, f"bn{i}", torch.nn.Identity())
                folded += 1
        down = getattr(sub, "downsample", None)
        if (isinstance(down, torch.nn.Sequential) and len(down) == 3 and isinstance(down[1], torch.nn.Conv2d)
                and isinstance(down[2], torch.nn.BatchNorm2d)):
            down[1], down[2] = fuse_conv_bn_eval(down[1], down[2]), torch.nn.Identity()
            folded += 1
    return folded


class MeanTokenPool(torch.nn.Module):
    """open_clip's `AttentionPool2d` computing only what its output reads: the mean token's attention.

    The same weights and the same result; the other tokens' queries and output
    projections, which it computes and drops, are left out."""

    def __init__(self, pool: AttentionPool2d) -> None:
        super().__init__()
        self.pool = pool

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        p = self.pool
        x = x.flatten(2).transpose(1, 2)  # N(HW)C
        x = torch.cat([x.mean(dim=1, keepdim=True), x], dim=1) + p.positional_embedding.to(x.dtype)
        n, length, c = x.shape
        heads = p.num_heads
        q = p.q_proj(x[:, :1]).reshape(n, 1, heads, c // heads).transpose(1, 2)
        k = p.k_proj(x).reshape(n, length, heads, c // heads).transpose(1, 2)
        v = p.v_proj(x).reshape(n, length, heads, c // heads).transpose(1, 2)
        return p.c_proj(F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(n, c))


def for_inference(model: torch.nn.Module, device: torch.device) -> bool:
    """Rewrite, in place, a frozen CLIP's image tower for scoring: batch norms folded, the attention pool
    reading its one token and, on a CPU, a tower that had batch norms (a ResNet) in channels-last layout.
    Returns whether inputs should come channels-last."""
    visual = getattr(model, "visual", model)
    if isinstance(getattr(visual, "attnpool", None), AttentionPool2d):
        visual.attnpool = MeanTokenPool(visual.attnpool)
    if not fold_batch_norms(visual) or device.type != "cpu":
        return False
    visual.to(memory_format=torch.channels_last)
    return True
