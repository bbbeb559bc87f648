"""Inference rewrites of a scorer's image tower: the same function in fewer passes over memory.

A search scores thousands of small drawings a second on a CPU, where a
convolutional tower (the bundled model's, open_clip's ResNets) spends more time
reading and writing activations than multiplying: each batch norm is a pass of
its own. Folded into the convolution before it, a frozen batch norm costs
nothing; in channels-last layout oneDNN's convolutions run without reordering.
On the bundled model (96 px, 64 drawings a batch, one thread of the 2-core
AMD EPYC) the two together encode 1.6x as many drawings per CPU second as
the model as trained (`scripts/bench_scorer.py`); embeddings agree to 1e-5.
Vision transformers have no batch norm and no convolution worth the layout:
they pass through untouched.
"""

from __future__ import annotations

import torch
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


def for_inference(model: torch.nn.Module, device: torch.device) -> bool:
    """Rewrite, in place, a frozen CLIP's image tower for scoring: batch norms folded and, on a CPU, a
    tower that had them (a ResNet) in channels-last layout. Returns whether inputs should come channels-last."""
    visual = getattr(model, "visual", model)
    if not fold_batch_norms(visual) or device.type != "cpu":
        return False
    visual.to(memory_format=torch.channels_last)
    return True
