"""A scorer with a known optimum: the IoU of each drawing's contour region with a target shape.

It reads the same uint8 drawings a CLIP scorer reads, so it exercises the
search end to end (draw, score, select) while the right answer is known: a
formation whose contour *is* the target scores ~0.9-1 (128 px drawings; robots
spaced along the outline cut its corners a little). Like CLIP it ignores where
the shape sits and how big it is: the target outline is placed on the
drawing's own centroid and scaled to its own area (upright, not rotated).

The region is everything a flood fill from the image corner cannot reach
through the drawn line: the contour, what it encloses, and the robots. The
drawer's margin keeps the corner white.
"""

from __future__ import annotations

import cv2
import numpy as np

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.formation.shapes import SHAPES, Shape, shape_named_in


def target_shape(prompt: str) -> Shape:
    """The vocabulary shape a prompt names: the IoU scorer's target."""
    name = shape_named_in(prompt)
    if name is None:
        raise UserError(f"the iou scorer needs a prompt naming a shape it knows ({', '.join(list(SHAPES)[:8])}, ...); "
                        f"{prompt!r} names none")
    return SHAPES[name]


class IouScorer:
    """score = IoU(region enclosed by the drawn contour, target outline at the region's centroid and area)."""

    def __init__(self, target: Shape | None = None, image_size: int = 128) -> None:
        self.image_size = image_size
        self.target = target
        self._prompted = target is None  # no target given: the prompt picks it
        self.id = f"iou:{target.name}" if target else "iou"

    def set_prompt(self, text: str) -> None:
        """Target the shape the prompt names, unless a target was given."""
        if self._prompted:
            self.target = target_shape(text)
            self.id = f"iou:{self.target.name}"

    def score(self, images: np.ndarray) -> np.ndarray:
        if self.target is None:
            raise RuntimeError("call set_prompt before score")
        _, h, w = images.shape
        outside, target = np.empty((h + 2, w + 2), np.uint8), np.empty((h, w), np.uint8)
        return np.array([self._iou(image, outside, target) for image in images])

    def _iou(self, image: np.ndarray, outside: np.ndarray, target: np.ndarray) -> float:
        """One drawing's IoU; `outside` and `target` are scratch buffers (flood-fill mask, target raster)."""
        assert self.target is not None
        ink = cv2.compare(image, 255, cv2.CMP_LT)
        outside.fill(0)
        cv2.floodFill(ink, outside, (0, 0), 1, flags=4 | cv2.FLOODFILL_MASK_ONLY | (1 << 8))
        region = 1 - outside[1:-1, 1:-1]
        area = cv2.countNonZero(region)
        if area == 0:
            return 0.0
        cols = cv2.reduce(region, 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel()
        rows = cv2.reduce(region, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel()
        centre = np.array([cols @ np.arange(len(cols)), rows @ np.arange(len(rows))]) / area
        outline = centre + self.target.polygon * [1.0, -1.0] * np.sqrt(area)  # y up -> image rows down
        target.fill(0)
        cv2.fillPoly(target, [np.round(outline * 16).astype(np.int32)], 1, shift=4)
        inter = cv2.countNonZero(cv2.bitwise_and(region, target))
        return inter / (area + cv2.countNonZero(target) - inter)
