"""Is a formation the shape? The judge: IoU of its drawn contour with an outline, both centred, equal area, upright.

One measure serves the end-to-end evaluation (`scripts/eval_formations.py`), the
layout's checks (`layout.py`) and the scorer's training labels: the region the
formation's contour encloses (hull or alpha, exactly as the drawer traces it),
centred on its centroid and scaled to area 1, against each outline rasterised
the same way (`shapes.polygon_mask`). It says nothing about the dots: those are
the scorer's business.
"""

from __future__ import annotations

import cv2
import numpy as np

from clipswarm_gcs.formation.params import ContourKind
from clipswarm_gcs.formation.render import contour_mask, region_outline
from clipswarm_gcs.formation.shapes import SHAPES, polygon_mask

JUDGE_RES, JUDGE_EXTENT = 160, 1.6
POSITIVE_IOU = 0.86
"""A drawing is taken for a convex shape only with at least this IoU with it (the end-to-end bar is 0.88)."""
CONCAVE_IOU = 0.7
"""The same for concave shapes, whose alpha contours lose thin parts and narrow notches."""

_SHAPE_FLAT = np.stack([polygon_mask(s.polygon, JUDGE_RES, JUDGE_EXTENT).ravel()
                        for s in SHAPES.values()]).astype(np.float32)
_SHAPE_AREA = _SHAPE_FLAT.sum(1)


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
