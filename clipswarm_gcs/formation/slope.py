"""The slope of a formation's score: its gradient in the robots' positions, for searches that climb it.

A score is scorer(draw(x)). The scorer is differentiable in its drawing's
pixels (`scorers.Differentiable`: autograd through the CLIP model), the
drawing is not (OpenCV's lines, tabulated dots, a hull). So the pixels'
gradient of the real drawing is pulled back through a soft twin of it in
torch (`SoftDrawing`): every dot a disk and every outline edge a segment
between two robots, with ink that fades over a pixel of distance, the darkest
ink winning as in the drawing. The twin need not draw what the drawer draws
pixel for pixel, only move its ink the same way as the robots move. Against
central differences of the real score (2m drawings a gradient) its gradient's
cosine is 0.7-0.9 on hull drawings, 0.8-0.96 on lights and 0.35-0.8 on alpha
shapes, whose drawn outline follows the filled region's pixels rather than
the robots (`tests/test_formation_slope.py`). It is computed only at the
pixels next to the drawing's ink, the only ones its ink can reach (lights
glow everywhere, so there it covers the whole image).
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from clipswarm_gcs.formation.params import ContourKind, DrawingKind
from clipswarm_gcs.formation.render import GLOW_GAIN, Drawer
from clipswarm_gcs.formation.scorers import Differentiable

GRADIENT_COST = 3
"""Evaluations one gradient is counted as: the scorer's pass forward and back, which costs about three
forward passes (`scripts/bench_scorer.py` measures it)."""


class SoftDrawing:
    """A differentiable twin of a `Drawer`'s drawings: (m, 2) canvas positions -> ink, as torch tensors."""

    def __init__(self, drawer: Drawer) -> None:
        self.drawer = drawer
        size = drawer.size
        rows, cols = np.mgrid[0:size, 0:size]
        self._pixels = torch.from_numpy(np.stack([cols.ravel(), rows.ravel()], 1).astype(np.float32))
        self._grow = np.ones((3, 3), np.uint8)
        self._blur = _gaussian_kernel(drawer.geometry.glow_sigma) if drawer.drawing == "lights" else None

    def pull_back(self, formations: np.ndarray, images: np.ndarray, pixel_gradient: np.ndarray) -> np.ndarray:
        """(k, m, 2) formations, their (k, s, s) uint8 drawings and each drawing's score gradient by pixel ->
        (k, m, 2) the score's gradient by position (canvas units), through the twin."""
        out = np.zeros(formations.shape)
        edges = self.drawer.outline_edges(formations)
        for j, (x, image, grad) in enumerate(zip(formations, images, pixel_gradient)):
            if self._blur is None:
                near = np.flatnonzero(cv2.dilate((image < 255).astype(np.uint8), self._grow))
            else:
                near = np.arange(image.size)
            positions = torch.tensor(x, dtype=torch.float32, requires_grad=True)
            ink = self.ink(positions, edges[j], torch.from_numpy(near))
            weight = torch.from_numpy(np.ascontiguousarray(grad.reshape(-1)[near], np.float32))
            (ink * weight).sum().backward()
            out[j] = positions.grad.numpy()
        return out

    def ink(self, positions: torch.Tensor, edges: np.ndarray, near: torch.Tensor) -> torch.Tensor:
        """Gray levels (255 white) at the flat pixel indices `near` of one formation's soft drawing."""
        g = self.drawer.geometry
        px = torch.stack(g.pixels(positions[:, 0], positions[:, 1]), 1)  # (col, row), as `Drawer.to_pixels`
        at = self._pixels[near]
        cover = (g.dot_radius + 0.5 - torch.cdist(at, px)).clamp(0, 1)  # (p, m) each dot's share of each pixel
        if len(edges):
            a, b = px[edges[:, 0]], px[edges[:, 1]]
            ab, ap = b - a, at[:, None] - a[None]
            t = ((ap * ab).sum(-1) / (ab * ab).sum(-1).clamp_min(1e-6)).clamp(0, 1)
            gap = (ap - t[..., None] * ab).norm(dim=-1)
            cover = torch.cat([cover, (g.line / 2 + 0.5 - gap).clamp(0, 1)], 1)
        ink = 255 * (1 - cover.max(1).values)
        if self._blur is None:
            return ink
        image = ink.reshape(1, 1, g.size, g.size)
        halo = F.conv2d(F.pad(image, [self._blur.shape[1] // 2] * 4, mode="replicate"), self._blur[None, None])
        halo = F.conv2d(halo, self._blur.T[None, None])
        return torch.minimum(image, 255 - GLOW_GAIN * (255 - halo)).reshape(-1)


def _gaussian_kernel(sigma: float) -> torch.Tensor:
    """(1, k) normalised Gaussian taps, as many as OpenCV's GaussianBlur takes for uint8 images."""
    half = int(round(3 * sigma))
    taps = np.exp(-(np.arange(-half, half + 1) ** 2) / (2 * sigma**2))
    return torch.from_numpy((taps / taps.sum()).astype(np.float32))[None]


class Slope:
    """Score gradients of formations in canvas units, and what they cost in evaluations.

    `limit` is the most evaluations its gradients may still spend (the search
    sets it to what its budget has left); asked for more, it returns None. The
    search counts what they spent with `take`.
    """

    cost = GRADIENT_COST

    def __init__(self, scorer: Differentiable, contour: ContourKind, drawing: DrawingKind) -> None:
        self.scorer = scorer
        self.drawer = Drawer(scorer.image_size, contour, drawing=drawing)
        self.twin = SoftDrawing(self.drawer)
        self.spent = 0
        self.limit = 0

    def __call__(self, formations: np.ndarray) -> np.ndarray | None:
        """(k, m, 2) formations -> (k, m, 2) d score / d position, or None when the budget cannot pay for it."""
        cost = self.cost * len(formations)
        if cost > self.limit:
            return None
        self.spent += cost
        self.limit -= cost
        images = self.drawer.draw(formations).images
        return self.twin.pull_back(formations, images, self.scorer.pixel_gradient(images))

    def take(self) -> int:
        """Evaluations spent since the last call."""
        spent, self.spent = self.spent, 0
        return spent
