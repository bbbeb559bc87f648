"""Judged formation drawings over the whole shape library: the bundled scorer's training stream.

The recipe (version 7's, widened from 32 polygons to every class of
`shape_library`): robots on and inside an outline, morphs from the warm-start
shapes, scatters and blobs, all drawn by the search's own `Drawer`, as contours
or as lights. Every drawing is labelled by the judge, not by the recipe that
made it (`formation.judge`: IoU of the drawn contour with each outline, equal
area, upright, here at 64 px so that one chunk meets thousands of outlines in
one matrix product; a class's IoU is its best outline's), as a soft target: a
drawing halfway between two shapes is partly both, so the score rises smoothly
as a formation morphs towards the prompt's shape, which is the slope the
search climbs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clipswarm_gcs.formation.judge import CONCAVE_IOU, JUDGE_EXTENT, POSITIVE_IOU, normalized_contour_mask
from clipswarm_gcs.formation.params import ContourKind, DrawingKind
from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.shapes import (PREDEFINED, interior_points, normalize_polygon, perimeter_points, place,
                                            polygon_mask)
from clipswarm_gcs.formation.types import CANVAS
from shape_library import Library

JUDGE_RES = 64
"""The training judge's grid: coarser than `judge.JUDGE_RES` so that a chunk meets thousands of outlines in one
product."""
BLOB_GAP = 0.08
"""A drawing is mostly a blob when its best IoU is this far below that class's bar."""
SHAPE_TEMPERATURE = 0.015
"""Soft targets: IoU units per e-fold of odds between two shapes (0.015: 0.03 IoU apart -> 88 % / 12 %)."""
BLOB_TEMPERATURE = 0.02
"""Soft targets: IoU units per e-fold of odds between "some shape" and a blob."""


# --------------------------------------------------------------------------- point sets

def _points_along(poly: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Points at the given arc-length fractions (0..1) of a closed polygon."""
    closed = np.vstack([poly, poly[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = fractions % 1.0 * cum[-1]
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = ((s - cum[i]) / np.maximum(seg[i], 1e-12))[:, None]
    return closed[i] * (1 - t) + closed[i + 1] * t


def on_and_inside(poly: np.ndarray, robots: int, on_contour: float, rng: np.random.Generator) -> np.ndarray:
    """Robots on a polygon's outline (evenly or randomly spaced) and the rest uniformly inside it."""
    n_edge = int(np.clip(round(robots * on_contour), 3, robots))
    if rng.random() < 0.5:
        edge = perimeter_points(poly, n_edge, offset=rng.uniform())
    else:
        edge = _points_along(poly, np.sort(rng.uniform(size=n_edge)))
    if robots == n_edge:
        return edge
    return np.vstack([edge, interior_points(poly, robots - n_edge, rng)])


def blob_polygon(rng: np.random.Generator) -> np.ndarray:
    """A random star-shaped outline: a circle whose log-radius is a few random harmonics."""
    a = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    k = np.arange(1, 7)[:, None]
    amp = rng.normal(0, 0.32, (6, 1)) / k**0.8
    logr = (amp * np.cos(k * a + rng.uniform(0, 2 * np.pi, (6, 1)))).sum(0)
    return normalize_polygon(np.exp(logr)[:, None] * np.stack([np.cos(a), np.sin(a)], 1))


def distorted(poly: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A vocabulary outline bent out of shape: smooth radial noise, a stretch, a shear or a dented vertex."""
    p = perimeter_points(poly, 80)
    how = rng.integers(4)
    if how == 0:
        a = np.arctan2(p[:, 1], p[:, 0])
        k = np.arange(1, 5)[:, None]
        bend = (rng.normal(0, 0.18, (4, 1)) * np.cos(k * a + rng.uniform(0, 6.3, (4, 1)))).sum(0)
        p = p * np.exp(bend)[:, None]
    elif how == 1:
        p = p * np.exp(rng.choice([-1, 1]) * rng.uniform(0.25, 0.6) * np.array([1, -1]))
    elif how == 2:
        p = p @ np.array([[1, rng.uniform(-0.7, 0.7)], [0, 1]])
    else:
        c = p[rng.integers(len(p))]
        w = np.exp(-np.sum((p - c) ** 2, 1) / (2 * rng.uniform(0.2, 0.5) ** 2))[:, None]
        p = p + w * rng.normal(0, 0.45, 2)
    return normalize_polygon(p)


def rotate_stretch(pts: np.ndarray, rng: np.random.Generator, max_deg: float, max_stretch: float) -> np.ndarray:
    """A small rotation and aspect change: variations that keep an upright shape the same shape."""
    t = np.deg2rad(rng.uniform(-max_deg, max_deg))
    s = np.exp(rng.uniform(-max_stretch, max_stretch))
    rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    return pts @ rot.T * np.array([s, 1 / s])


def place_on_canvas(pts: np.ndarray, rng: np.random.Generator, canvas: float = CANVAS) -> np.ndarray:
    """Scale and move a shape-unit point set to a random size and position that fits the canvas."""
    scaled = place(pts, 2 * rng.uniform(0.2, 0.48) * canvas, np.zeros(2))
    ext = np.ptp(scaled, axis=0) / 2
    room = np.maximum(canvas / 2 - ext - 1.0, 0)
    centre = canvas / 2 + rng.uniform(-room, room)
    return np.clip(scaled + centre, 0, canvas)


def scatter(robots: int, rng: np.random.Generator, canvas: float = CANVAS) -> np.ndarray:
    """A random formation: uniform over the canvas (the search's random start) or over a random box or cloud."""
    how = rng.integers(3)
    if how == 0:
        return rng.uniform(0, canvas, (robots, 2))
    if how == 1:
        lo = rng.uniform(0, canvas * 0.5, 2)
        hi = lo + rng.uniform(canvas * 0.2, canvas - lo)
        return rng.uniform(lo, hi, (robots, 2))
    centres = rng.uniform(0.25 * canvas, 0.75 * canvas, (rng.integers(1, 4), 2))
    pts = centres[rng.integers(len(centres), size=robots)] + rng.normal(0, rng.uniform(5, 18), (robots, 2))
    return np.clip(pts, 0, canvas)


def _from_top(poly: np.ndarray, count: int) -> np.ndarray:
    """`count` points evenly along an outline, starting where it crosses straight up from its centroid."""
    dense = perimeter_points(poly, count)
    up = np.argmin(np.abs(np.angle(dense[:, 0] + 1j * dense[:, 1]) - np.pi / 2))
    return np.roll(dense, -up, axis=0)


def morph(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """An outline a fraction `t` of the way from outline `a` to outline `b`, matched by arc length from the top.

    The search reaches a shape by morphing what it has (its warm start is
    square, triangle, circle...) step by step; drawings along such paths teach
    the model a score that rises all the way, not only at the destination.
    """
    return normalize_polygon((1 - t) * _from_top(a, 120) + t * _from_top(b, 120))


# --------------------------------------------------------------------------- judged chunks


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
        """(n, classes + 2) training targets: how much each drawing is each class, scatter and blob last.

        P(some shape) is a logistic in how far the best IoU clears that class's bar
        (half at `bar - BLOB_GAP / 2`); the rest is the blob. Among shapes the odds
        follow the IoUs (`SHAPE_TEMPERATURE`), so near-twins share a drawing that is
        both, and a morph from a triangle into a diamond hands its mass over gradually.
        """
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
                poly = blob_polygon(rng) if rng.random() < 0.4 else distorted(self.lib.classes[k].polygons[0], rng)
                pts = on_and_inside(poly, robots, rng.uniform(0.15, 0.9), rng)
                pts = pts + rng.normal(0, rng.uniform(0.0, 0.08), pts.shape)
                meant[i] = self.k + 1
            else:
                k = self._pick(kind)
                u = rng.random()
                share = 1.0 if u < 0.35 else float(rng.uniform(0.5, 1.0) if u < 0.8 else rng.uniform(0.1, 0.5))
                pts = on_and_inside(self._outline(k), robots, share, rng)
                pts = rotate_stretch(pts, rng, 6.0, 0.07) + rng.normal(0, rng.uniform(0, 0.03), pts.shape)
                meant[i] = k
            forms.append(place_on_canvas(pts, rng))
        formations = np.stack(forms)
        targets = np.zeros((n, self.k + 2), np.float32)
        targets[scattered, self.k] = 1.0
        if not scattered.all():
            targets[~scattered] = self.judge.soft_targets(self.judge.ious(formations[~scattered], kind))
        images = self._drawers[kind, drawing].draw(formations).images.copy()
        return Chunk(images, targets, meant, formations, kind, drawing)
