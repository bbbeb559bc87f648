"""Labelled drawings of robot formations for the bundled scorer, and the judge that labels them.

The bundled model only ever sees what the search shows it, so its data is drawn
by the search's own `Drawer` (hull or alpha contour plus dots, same size) from
point sets sampled on and inside the vocabulary's shapes, with the robot counts,
placements and jitter the search produces, plus hard negatives: uniform
scatters (the search's random formations), irregular blobs with many interior
robots, and shapes distorted just enough to stop being themselves.

Every drawing is labelled by an independent judge rather than by the recipe
that made it: the IoU of its drawn contour with each vocabulary outline, both
centred and scaled to equal area, upright (`contour_ious`). A drawing keeps a
shape's label only if it is that shape by the same measure the end-to-end
evaluation uses, and a blob is a blob only if it is far from every shape.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import cv2
import numpy as np

from clipswarm_gcs.formation.render import ContourKind, Drawer, contour_mask, region_outline
from clipswarm_gcs.formation.shapes import (SHAPES, interior_points, words, normalize_polygon, perimeter_points,
                                            polygon_mask)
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
BLOB_IOU = 0.78
"""A drawing is labelled a blob only if its contour stays below this IoU with every shape."""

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


def normalized_contour_mask(points: np.ndarray, kind: ContourKind) -> np.ndarray:
    """The region a formation's contour encloses, centred on its centroid and scaled to area 1 (y up).

    `points` is one formation (m, 2) in any units; the result is rasterised like
    `shapes.polygon_mask(..., JUDGE_RES, JUDGE_EXTENT)` so the two compare directly.
    """
    span = float(np.ptp(points, axis=0).max()) or 1.0
    res = 256
    px = (points - points.min(axis=0)) / span * (res - 9) + 4
    px[:, 1] = res - 1 - px[:, 1]
    region = region_outline(px, res, kind)[0]
    mom = cv2.moments(region, binaryImage=True)
    if mom["m00"] < 1:
        return np.zeros((JUDGE_RES, JUDGE_RES), bool)
    centre = np.array([mom["m10"], mom["m01"]]) / mom["m00"]
    q = (px - centre) / np.sqrt(mom["m00"])
    q[:, 1] = -q[:, 1]
    return contour_mask(q, kind, JUDGE_RES, JUDGE_EXTENT)


def contour_ious(formations: np.ndarray, kind: ContourKind) -> np.ndarray:
    """(n, len(SHAPES)) IoU of each formation's drawn contour with every vocabulary shape (equal area, upright)."""
    formations = np.asarray(formations, float).reshape(-1, *np.shape(formations)[-2:])
    masks = np.stack([normalized_contour_mask(f, kind) for f in formations]).reshape(len(formations), -1)
    masks = masks.astype(np.float32)
    inter = masks @ _SHAPE_FLAT.T
    union = masks.sum(1, keepdims=True) + _SHAPE_AREA - inter
    return inter / np.maximum(union, 1)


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
    lo, hi = pts.min(0), pts.max(0)
    half = rng.uniform(0.2, 0.48) * canvas
    scaled = (pts - (lo + hi) / 2) * (2 * half / max(float((hi - lo).max()), 1e-9))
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


# --------------------------------------------------------------------------- batches

@dataclass
class Sample:
    """Labelled drawings of one robot count and one contour kind."""

    images: np.ndarray  # (n, size, size) uint8, owned (not a drawer view)
    labels: np.ndarray  # (n,) int, index into CLASSES
    formations: np.ndarray  # (n, m, 2) canvas units
    contour: ContourKind


class FormationData:
    """Generates judged, labelled drawings in the search's exact style, chunk by chunk."""

    _CONVEX = [i for i, s in enumerate(SHAPES.values()) if s.convex]
    _SCATTER, _BLOB = CLASSES.index(SCATTER), CLASSES.index(BLOB)

    def __init__(self, size: int, seed: int = 0, robots: tuple[int, int] = (16, 100),
                 negative_share: float = 0.3, concave_weight: float = 2.0, alpha_min_robots: int = 16) -> None:
        """`concave_weight`: how much more often a concave shape is drawn than a convex one (the
        judge rejects more of their drawings); `alpha_min_robots`: fewest robots in an alpha
        drawing (below ~35 an alpha contour rarely keeps a concave outline)."""
        self.size, self.robots, self.negative_share = size, robots, negative_share
        self.concave_weight, self.alpha_min_robots = concave_weight, alpha_min_robots
        self.rng = np.random.default_rng(seed)
        self._drawers = {k: Drawer(size, k) for k in ("hull", "alpha")}
        self._polys = [s.polygon for s in SHAPES.values()]

    def sample(self, n: int, robots: int | None = None, contour: ContourKind | None = None) -> Sample:
        """About `n` drawings of `robots` robots (random when None, 70 a third of the time) with one contour kind."""
        rng = self.rng
        kind: ContourKind = contour or ("hull" if rng.random() < 0.5 else "alpha")
        if robots is None:
            low = max(self.robots[0], self.alpha_min_robots) if kind == "alpha" else self.robots[0]
            robots = 70 if rng.random() < 1 / 3 else int(rng.integers(low, self.robots[1], endpoint=True))
        allowed = self._CONVEX if kind == "hull" else np.arange(len(SHAPES))
        weight = np.array([1.0 if SHAPES[CLASSES[i]].convex else self.concave_weight for i in allowed])
        weight /= weight.sum()
        forms, intended = [], []
        for _ in range(n):
            r = rng.random()
            if r < self.negative_share * 0.3:
                forms.append(scatter(robots, rng))
                intended.append(self._SCATTER)
                continue
            if r < self.negative_share:
                poly = _blob_polygon(rng) if rng.random() < 0.4 else _distorted(self._polys[rng.choice(allowed)], rng)
                pts = _on_and_inside(poly, robots, rng.uniform(0.15, 0.9), rng)
                pts = pts + rng.normal(0, rng.uniform(0.0, 0.08), pts.shape)
                intended.append(self._BLOB)
            else:
                k = int(rng.choice(allowed, p=weight))
                on = 1.0 if rng.random() < 0.35 else rng.uniform(0.45, 1.0)
                pts = _on_and_inside(self._polys[k], robots, on, rng)
                pts = _rotate_stretch(pts, rng, 6.0, 0.07) + rng.normal(0, rng.uniform(0, 0.035), pts.shape)
                intended.append(k)
            forms.append(place_on_canvas(pts, rng))
        formations = np.stack(forms)
        labels = self.judge(formations, np.array(intended), kind)
        keep = labels >= 0
        images = self._drawers[kind].draw(formations[keep]).images.copy()
        return Sample(images, labels[keep], formations[keep], kind)

    def judge(self, formations: np.ndarray, intended: np.ndarray, kind: ContourKind) -> np.ndarray:
        """Final labels from contour IoU; -1 marks drawings too ambiguous to use.

        A shape keeps its label when its contour matches it best and well enough
        (`MIN_IOU`); anything far from every shape is a blob; a blob that turned
        out to be a good shape takes that shape's label. Scatters are kept as they are.
        """
        labels = intended.copy()
        check = intended != self._SCATTER
        if not check.any():
            return labels
        ious = contour_ious(formations[check], kind)
        best, top = ious.argmax(1), ious.max(1)
        want = intended[check]
        good = (top >= MIN_IOU[best]) & ((kind == "alpha") | np.isin(best, self._CONVEX))
        out = np.full(len(ious), -1)
        out[(want == self._BLOB) & good] = best[(want == self._BLOB) & good]
        out[(want != self._BLOB) & good & (best == want)] = want[(want != self._BLOB) & good & (best == want)]
        out[top < BLOB_IOU] = self._BLOB
        labels[check] = out
        return labels
