"""Judged formation drawings over the whole shape library: the bundled scorer's training stream.

The recipe is `formation.training_data.FormationData`'s (robots on and inside an
outline, morphs from the warm-start shapes, scatters and blobs, the search's own
`Drawer`), widened from 32 polygons to every class of `shape_library`. The judge
too is the same measure (IoU of the drawn contour with each outline, equal area,
upright), at 64 px so that one chunk is judged against thousands of outlines in
one matrix product; a class's IoU is its best outline's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clipswarm_gcs.formation.render import ContourKind, Drawer, DrawingKind
from clipswarm_gcs.formation.shapes import PREDEFINED, polygon_mask
from clipswarm_gcs.formation.training_data import (BLOB_GAP, BLOB_TEMPERATURE, SHAPE_TEMPERATURE, CONCAVE_IOU,
                                                   POSITIVE_IOU, _blob_polygon, _distorted, _on_and_inside,
                                                   _rotate_stretch, morph, normalized_contour_mask,
                                                   place_on_canvas, scatter)
from shape_library import Library

JUDGE_RES = 64
JUDGE_EXTENT = 1.6
SCATTER, BLOB = "random scatter", "irregular blob"


@dataclass
class Chunk:
    images: np.ndarray  # (n, size, size) uint8
    targets: np.ndarray  # (n, classes + 2) soft targets; the last two columns are scatter and blob
    meant: np.ndarray  # (n,) the class the recipe drew (scatter/blob ids for those)
    formations: np.ndarray
    contour: ContourKind
    drawing: DrawingKind


class Judge:
    """IoU of drawn contours with every class's outlines at `JUDGE_RES`, and soft targets from them."""

    def __init__(self, lib: Library) -> None:
        owner, masks = [], []
        for i, c in enumerate(lib.classes):
            for p in c.polygons:
                owner.append(i)
                masks.append(polygon_mask(p, JUDGE_RES, JUDGE_EXTENT).ravel())
        self.owner = np.array(owner)
        self.flat = np.stack(masks).astype(np.float32)
        self.area = self.flat.sum(1)
        self.k = len(lib.classes)
        self.bar = np.array([POSITIVE_IOU if c.convex else CONCAVE_IOU for c in lib.classes]) - 0.04
        """The 64 px judge reads a few hundredths lower than the 160 px one; the bars follow it."""

    def ious(self, formations: np.ndarray, kind: ContourKind) -> np.ndarray:
        m = np.stack([normalized_contour_mask(f, kind, JUDGE_RES).ravel() for f in formations]).astype(np.float32)
        inter = m @ self.flat.T
        per_outline = inter / np.maximum(m.sum(1, keepdims=True) + self.area - inter, 1)
        out = np.zeros((len(formations), self.k), np.float32)
        np.maximum.at(out.T, self.owner, per_outline.T)
        return out

    def soft_targets(self, ious: np.ndarray) -> np.ndarray:
        """As `training_data.soft_targets`, over the library's classes plus scatter and blob."""
        best = ious.argmax(1)
        clear = ious.max(1) - (self.bar[best] - BLOB_GAP / 2)
        p_shape = 1.0 / (1.0 + np.exp(-clear / BLOB_TEMPERATURE))
        z = np.exp((ious - ious.max(1, keepdims=True)) / SHAPE_TEMPERATURE)
        out = np.zeros((len(ious), self.k + 2), np.float32)
        out[:, :self.k] = z / z.sum(1, keepdims=True) * p_shape[:, None]
        out[:, self.k + 1] = 1.0 - p_shape
        return out


class VocabularyData:
    """Chunks of judged drawings (one robot count, one contour kind each) over the whole library."""

    def __init__(self, lib: Library, size: int, seed: int = 0, robots: tuple[int, int] = (16, 100),
                 negative_share: float = 0.2, morph_share: float = 0.2, geometric_share: float = 0.2,
                 lights_share: float = 0.25) -> None:
        """`lights_share`: chunks drawn as lights (dots with a glow, no line), the audience's view that
        `--drawing lights` searches with and the layout polish scores."""
        self.lib, self.size, self.robots = lib, size, robots
        self.negative_share, self.morph_share, self.geometric_share = negative_share, morph_share, geometric_share
        self.lights_share = lights_share
        self.rng = np.random.default_rng(seed)
        self.judge = Judge(lib)
        self.k = len(lib.classes)
        self.convex = np.array([c.convex for c in lib.classes])
        self.geometric = np.array(["geometric" in c.sources for c in lib.classes])
        names = [c.name for c in lib.classes]
        self.start = [names.index(p) for p in PREDEFINED]
        self._drawers = {(k, d): Drawer(size, k, drawing=d) for k in ("hull", "alpha") for d in ("contour", "lights")}

    def _pick(self, kind: ContourKind) -> int:
        rng = self.rng
        ok = self.convex if kind == "hull" else np.ones(self.k, bool)
        pool = np.nonzero(ok & self.geometric)[0] if rng.random() < self.geometric_share else np.nonzero(ok)[0]
        return int(rng.choice(pool))

    def _outline(self, k: int) -> np.ndarray:
        rng = self.rng
        polys = self.lib.classes[k].polygons
        poly = polys[rng.integers(len(polys))]
        if rng.random() < self.morph_share:
            return morph(self.lib.classes[int(rng.choice(self.start))].polygons[0], poly, float(rng.uniform(0.2, 1)))
        return poly

    def sample(self, n: int) -> Chunk:
        rng = self.rng
        kind: ContourKind = "hull" if rng.random() < 0.4 else "alpha"
        drawing: DrawingKind = "lights" if rng.random() < self.lights_share else "contour"
        robots = 70 if rng.random() < 1 / 3 else int(rng.integers(*self.robots, endpoint=True))
        forms, meant = [], np.zeros(n, int)
        scattered = np.zeros(n, bool)
        for i in range(n):
            r = rng.random()
            if r < self.negative_share * 0.3:
                forms.append(scatter(robots, rng))
                scattered[i], meant[i] = True, self.k
                continue
            if r < self.negative_share:
                k = self._pick(kind)
                poly = _blob_polygon(rng) if rng.random() < 0.4 else _distorted(self.lib.classes[k].polygons[0], rng)
                pts = _on_and_inside(poly, robots, rng.uniform(0.15, 0.9), rng)
                pts = pts + rng.normal(0, rng.uniform(0.0, 0.08), pts.shape)
                meant[i] = self.k + 1
            else:
                k = self._pick(kind)
                u = rng.random()
                share = 1.0 if u < 0.35 else float(rng.uniform(0.5, 1.0) if u < 0.8 else rng.uniform(0.1, 0.5))
                pts = _on_and_inside(self._outline(k), robots, share, rng)
                pts = _rotate_stretch(pts, rng, 6.0, 0.07) + rng.normal(0, rng.uniform(0, 0.03), pts.shape)
                meant[i] = k
            forms.append(place_on_canvas(pts, rng))
        formations = np.stack(forms)
        targets = np.zeros((n, self.k + 2), np.float32)
        targets[scattered, self.k] = 1.0
        if not scattered.all():
            targets[~scattered] = self.judge.soft_targets(self.judge.ious(formations[~scattered], kind))
        images = self._drawers[kind, drawing].draw(formations).images.copy()
        return Chunk(images, targets, meant, formations, kind, drawing)
