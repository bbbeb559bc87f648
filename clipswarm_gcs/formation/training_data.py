"""Labelled drawings of robot formations for the bundled scorer, and the judge that labels them.

The bundled model only ever sees what the search shows it, so its data is drawn
by the search's own `Drawer` (hull or alpha contour plus dots, same size) from
point sets sampled on and inside the vocabulary's shapes, with the robot counts,
placements and jitter the search produces, plus hard negatives: uniform
scatters (the search's random formations), irregular blobs with many interior
robots, and shapes distorted just enough to stop being themselves.

Every drawing is labelled by an independent judge rather than by the recipe
that made it: the IoU of its drawn contour with each vocabulary outline, both
centred and scaled to equal area, upright (`contour_ious`), the measure the
end-to-end evaluation uses. Training takes the judge's verdict as a soft
target (`soft_targets`): a drawing halfway between two shapes is partly both,
so the model's score rises smoothly as a formation morphs towards the prompt's
shape, which is the slope the search climbs. Evaluation takes hard labels
(`hard_labels`), dropping the drawings that are too close to call.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import cv2
import numpy as np

from clipswarm_gcs.formation.render import ContourKind, Drawer, contour_mask, region_outline
from clipswarm_gcs.formation.shapes import (PREDEFINED, SHAPES, interior_points, words, normalize_polygon,
                                            perimeter_points, place, polygon_mask)
from clipswarm_gcs.formation.types import CANVAS

SCATTER, BLOB = "random scatter", "irregular blob"
NEGATIVES: dict[str, tuple[str, ...]] = {
    SCATTER: ("random dots", "scattered points", "a cloud of dots", "random points", "noise", "a random swarm"),
    BLOB: ("a blob", "an irregular shape", "a random shape", "a wobbly outline", "a lumpy shape", "a messy shape"),
}
"""Classes the search must not mistake for a shape; their captions are the scorer's rivals too."""

CLASSES: tuple[str, ...] = (*SHAPES, *NEGATIVES)
"""Every label, shapes first (index i < len(SHAPES) is `list(SHAPES)[i]`)."""

TEMPLATES: tuple[str, ...] = (
    "{}", "a {}", "the {}", "the contour of a {}", "a shape of a {}", "a {} outline", "the shape of a {}",
    "an outline of a {}", "a {} shape", "a drawing of a {}", "a formation of a {}", "robots forming a {}",
    "drones in the shape of a {}", "a swarm shaped like a {}", "the outline of the {}", "a {} formation",
)
FILLERS: tuple[str, ...] = ("please", "make", "form", "draw", "show", "me", "big", "small", "nice", "simple",
                            "with", "the", "robots", "drones", "swarm", "like", "black", "on", "white")
"""Words a person adds around a shape name; mixed into training captions so they do not derail the text tower."""

JUDGE_RES, JUDGE_EXTENT = 160, 1.6
POSITIVE_IOU = 0.86
"""A drawing is labelled as a shape only if its contour has at least this IoU with it (and none higher)."""
CONCAVE_IOU = 0.7
"""The same for concave shapes, whose alpha contours lose thin parts and narrow notches."""
BLOB_GAP = 0.08
"""A drawing is labelled a blob when its best IoU is this far below that shape's bar (`MIN_IOU`)."""
CLEAR_GAP = 0.02
"""A hard label needs its shape's IoU this far above the next shape's; closer calls are dropped."""
SHAPE_TEMPERATURE = 0.015
"""Soft targets: IoU units per e-fold of odds between two shapes (0.015: 0.03 IoU apart -> 88 % / 12 %)."""
BLOB_TEMPERATURE = 0.02
"""Soft targets: IoU units per e-fold of odds between "some shape" and a blob."""

def class_words(name: str) -> tuple[str, ...]:
    """Every phrase that names a class: a shape's canonical name and synonyms, or a negative's captions."""
    return SHAPES[name].words if name in SHAPES else (name, *NEGATIVES[name])


def caption(name: str, rng: np.random.Generator, fillers: float = 0.15) -> str:
    """A caption for a class from the templates, sometimes with filler words around it."""
    phrase = class_words(name)[rng.integers(len(class_words(name)))]
    if name in NEGATIVES and rng.random() < 0.5:
        phrase = name  # in a template, as the scorer's rival captions put it
    if phrase.startswith(("the ", "a ", "an ")) or phrase in NEGATIVES.get(name, ()):
        text = phrase
    else:
        text = TEMPLATES[rng.integers(len(TEMPLATES))].format(phrase)
        text = re.sub(r"\ba (?=[aeiou])", "an ", text)
    if rng.random() < fillers:
        w = text.split()
        w.insert(int(rng.integers(len(w) + 1)), FILLERS[rng.integers(len(FILLERS))])
        text = " ".join(w)
    return text


def caption_vocabulary() -> list[str]:
    """Every word the captions can contain, sorted (the bundled tokenizer's vocabulary)."""
    vocab = {w for t in TEMPLATES for w in words(t.format(""))} | set(FILLERS) | {"an"}
    for name in CLASSES:
        vocab |= {w for phrase in class_words(name) for w in words(phrase)}
    return sorted(vocab)


# --------------------------------------------------------------------------- the judge

_SHAPE_MASKS = np.stack([polygon_mask(s.polygon, JUDGE_RES, JUDGE_EXTENT) for s in SHAPES.values()])
_SHAPE_FLAT = _SHAPE_MASKS.reshape(len(SHAPES), -1).astype(np.float32)
_SHAPE_AREA = _SHAPE_FLAT.sum(1)
MIN_IOU = np.array([POSITIVE_IOU if s.convex else CONCAVE_IOU for s in SHAPES.values()])
"""The IoU a drawing needs with a shape to be labelled as that shape."""


def normalized_contour_mask(points: np.ndarray, kind: ContourKind, res: int = JUDGE_RES,
                            trace: int = 256) -> np.ndarray:
    """The region a formation's contour encloses, centred on its centroid and scaled to area 1 (y up).

    `points` is one formation (m, 2) in any units; the result is rasterised like
    `shapes.polygon_mask(..., res, JUDGE_EXTENT)` so the two compare directly.
    The centroid and area come from the region traced on a `trace` x `trace` grid.
    """
    span = float(np.ptp(points, axis=0).max()) or 1.0
    px = (points - points.min(axis=0)) / span * (trace - 9) + 4
    px[:, 1] = trace - 1 - px[:, 1]
    region = region_outline(px, trace, kind)[0]
    mom = cv2.moments(region, binaryImage=True)
    if mom["m00"] < 1:
        return np.zeros((res, res), bool)
    centre = np.array([mom["m10"], mom["m01"]]) / mom["m00"]
    q = (px - centre) / np.sqrt(mom["m00"])
    q[:, 1] = -q[:, 1]
    return contour_mask(q, kind, res, JUDGE_EXTENT)


def contour_ious(formations: np.ndarray, kind: ContourKind) -> np.ndarray:
    """(n, len(SHAPES)) IoU of each formation's drawn contour with every vocabulary shape (equal area, upright)."""
    formations = np.asarray(formations, float).reshape(-1, *np.shape(formations)[-2:])
    masks = np.stack([normalized_contour_mask(f, kind) for f in formations]).reshape(len(formations), -1)
    masks = masks.astype(np.float32)
    inter = masks @ _SHAPE_FLAT.T
    union = masks.sum(1, keepdims=True) + _SHAPE_AREA - inter
    return inter / np.maximum(union, 1)


def shape_top1(image_embeddings: np.ndarray, shape_text_embeddings: np.ndarray, labels: np.ndarray) -> float:
    """Zero-shot top-1 of the drawings of shapes over one caption per shape (`SHAPES` order): the model card's bar.

    Embeddings are L2-normalised rows; `labels` are hard labels (`hard_labels`),
    of which only the shapes' count.
    """
    labels = np.asarray(labels)
    is_shape = (labels >= 0) & (labels < len(SHAPES))
    sims = np.asarray(image_embeddings)[is_shape] @ np.asarray(shape_text_embeddings).T
    return float((sims.argmax(1) == labels[is_shape]).mean())


_SCATTER_ID, _BLOB_ID = CLASSES.index(SCATTER), CLASSES.index(BLOB)


def soft_targets(ious: np.ndarray) -> np.ndarray:
    """(n, len(CLASSES)) training targets from the judge's IoUs: how much each drawing is each class.

    P(some shape) is a logistic in how far the best IoU clears that shape's bar
    (half at `MIN_IOU - BLOB_GAP / 2`); the rest is the blob. Among shapes the
    odds follow the IoUs (`SHAPE_TEMPERATURE`), so near-twins such as circle and
    octagon share a drawing that is both, and a morph from a triangle into a
    diamond hands its mass over gradually.
    """
    best = ious.argmax(1)
    clear = ious.max(1) - (MIN_IOU[best] - BLOB_GAP / 2)
    p_shape = 1.0 / (1.0 + np.exp(-clear / BLOB_TEMPERATURE))
    z = (ious - ious.max(1, keepdims=True)) / SHAPE_TEMPERATURE
    shares = np.exp(z) / np.exp(z).sum(1, keepdims=True)
    out = np.zeros((len(ious), len(CLASSES)), np.float32)
    out[:, : len(SHAPES)] = shares * p_shape[:, None]
    out[:, _BLOB_ID] = 1.0 - p_shape
    return out


def hard_labels(ious: np.ndarray) -> np.ndarray:
    """(n,) the judge's verdict as one class each, -1 where it is too close to call (evaluation labels).

    A shape when its IoU is the highest, clears the shape's bar and beats the
    runner-up by `CLEAR_GAP`; a blob when the best IoU is `BLOB_GAP` below its bar.
    """
    order = np.sort(ious, axis=1)
    best, top, second = ious.argmax(1), order[:, -1], order[:, -2]
    out = np.full(len(ious), -1)
    clear = (top >= MIN_IOU[best]) & (top - second >= CLEAR_GAP)
    out[clear] = best[clear]
    out[top < MIN_IOU[best] - BLOB_GAP] = _BLOB_ID
    return out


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


def _on_and_inside(poly: np.ndarray, robots: int, on_contour: float, rng: np.random.Generator) -> np.ndarray:
    """Robots on a polygon's outline (evenly or randomly spaced) and the rest uniformly inside it."""
    n_edge = int(np.clip(round(robots * on_contour), 3, robots))
    if rng.random() < 0.5:
        edge = perimeter_points(poly, n_edge, offset=rng.uniform())
    else:
        edge = _points_along(poly, np.sort(rng.uniform(size=n_edge)))
    if robots == n_edge:
        return edge
    return np.vstack([edge, interior_points(poly, robots - n_edge, rng)])


def _blob_polygon(rng: np.random.Generator) -> np.ndarray:
    """A random star-shaped outline: a circle whose log-radius is a few random harmonics."""
    a = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    k = np.arange(1, 7)[:, None]
    amp = rng.normal(0, 0.32, (6, 1)) / k**0.8
    logr = (amp * np.cos(k * a + rng.uniform(0, 2 * np.pi, (6, 1)))).sum(0)
    return normalize_polygon(np.exp(logr)[:, None] * np.stack([np.cos(a), np.sin(a)], 1))


def _distorted(poly: np.ndarray, rng: np.random.Generator) -> np.ndarray:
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


def _rotate_stretch(pts: np.ndarray, rng: np.random.Generator, max_deg: float, max_stretch: float) -> np.ndarray:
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


# --------------------------------------------------------------------------- batches

@dataclass
class Sample:
    """Judged drawings of one robot count and one contour kind."""

    images: np.ndarray  # (n, size, size) uint8, owned (not a drawer view)
    targets: np.ndarray  # (n, len(CLASSES)) float32 soft targets, rows sum to 1
    labels: np.ndarray  # (n,) int hard labels (index into CLASSES), -1: too close to call
    formations: np.ndarray  # (n, m, 2) canvas units
    contour: ContourKind


class FormationData:
    """Generates judged, labelled drawings in the search's exact style, chunk by chunk."""

    _CONVEX = [i for i, s in enumerate(SHAPES.values()) if s.convex]
    _START = [list(SHAPES).index(name) for name in PREDEFINED]

    def __init__(self, size: int, seed: int = 0, robots: tuple[int, int] = (16, 100),
                 negative_share: float = 0.3, morph_share: float = 0.25, concave_weight: float = 2.0) -> None:
        """`negative_share`: scatters (3 in 10) and blobs (7 in 10) together; `morph_share`: part of the
        shape drawings that are morphs between two shapes (half of them from a warm-start shape);
        `concave_weight`: how much more often a concave shape is drawn than a convex one."""
        self.size, self.robots, self.negative_share = size, robots, negative_share
        self.morph_share, self.concave_weight = morph_share, concave_weight
        self.rng = np.random.default_rng(seed)
        self._drawers = {k: Drawer(size, k) for k in ("hull", "alpha")}
        self._polys = [s.polygon for s in SHAPES.values()]

    def _outline(self, allowed: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, int]:
        """A shape's outline, or a morph between two, and the class the recipe meant (blob for bent ones)."""
        rng = self.rng
        if rng.random() < self.negative_share * 0.7 / (1 - self.negative_share * 0.3):  # blobs, given no scatter
            poly = _blob_polygon(rng) if rng.random() < 0.4 else _distorted(self._polys[rng.choice(allowed)], rng)
            return poly, _BLOB_ID
        k = int(rng.choice(allowed, p=weight))
        if rng.random() < self.morph_share:
            a = int(rng.choice(self._START)) if rng.random() < 0.5 else int(rng.choice(allowed))
            return morph(self._polys[a], self._polys[k], float(rng.uniform())), k
        return self._polys[k], k

    def _on_outline_share(self) -> float:
        """Share of robots on a shape's outline: all, most, or (as in the search's winners) a few hull robots."""
        r = self.rng.random()
        return 1.0 if r < 0.3 else float(self.rng.uniform(0.45, 1.0) if r < 0.7 else self.rng.uniform(0.06, 0.45))

    def sample(self, n: int, robots: int | None = None, contour: ContourKind | None = None) -> Sample:
        """`n` drawings of `robots` robots (random when None, 70 a third of the time) with one contour kind."""
        rng = self.rng
        kind: ContourKind = contour or ("hull" if rng.random() < 0.5 else "alpha")
        if robots is None:
            robots = 70 if rng.random() < 1 / 3 else int(rng.integers(*self.robots, endpoint=True))
        allowed = np.array(self._CONVEX if kind == "hull" else np.arange(len(SHAPES)))
        weight = np.array([1.0 if SHAPES[CLASSES[i]].convex else self.concave_weight for i in allowed])
        weight /= weight.sum()
        forms, scattered = [], np.zeros(n, bool)
        for i in range(n):
            if rng.random() < self.negative_share * 0.3:
                forms.append(scatter(robots, rng))
                scattered[i] = True
                continue
            poly, meant = self._outline(allowed, weight)
            if meant == _BLOB_ID:
                pts = _on_and_inside(poly, robots, rng.uniform(0.15, 0.9), rng)
                pts = pts + rng.normal(0, rng.uniform(0.0, 0.08), pts.shape)
            else:
                pts = _on_and_inside(poly, robots, self._on_outline_share(), rng)
                pts = _rotate_stretch(pts, rng, 6.0, 0.07) + rng.normal(0, rng.uniform(0, 0.035), pts.shape)
            forms.append(place_on_canvas(pts, rng))
        formations = np.stack(forms)
        targets = np.zeros((n, len(CLASSES)), np.float32)
        labels = np.full(n, _SCATTER_ID)
        targets[scattered, _SCATTER_ID] = 1.0
        if not scattered.all():  # scatters are scatters whatever their hull: the judge labels the rest
            ious = contour_ious(formations[~scattered], kind)
            targets[~scattered] = soft_targets(ious)
            labels[~scattered] = hard_labels(ious)
        images = self._drawers[kind].draw(formations).images.copy()
        return Sample(images, targets, labels, formations, kind)
