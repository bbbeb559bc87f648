"""`Drawer` (Algorithm 1, step 3): formations -> drawings, in batches.

A "contour" drawing (the default) is the formation's contour as a black line on
white with every robot as a black dot, the style the paper shows and the
bundled scorer is trained on. The contour is the convex hull (the paper) or an
alpha shape (the follow-up paper, arXiv 2403.13467), which can follow concave
outlines such as a star. A "lights" drawing is what a show's audience sees:
the dots alone, each with a soft glow, and no line. It keeps the
scorers' polarity, dark on white (the negative of a night photograph): the
`Scorer` protocol, the bundled model's training drawings and the IoU scorer's
flood fill all read dark ink on a white ground, and a black sky would be ink to
all three. Both kinds split the robots into contour and interior alike.

The hot loop renders into one reused uint8 buffer (allocating per call costs
~5x more) and stamps dots with numpy indexing rather than one OpenCV call per
robot. The canvas square [0, CANVAS]^2 (y up) maps onto the image with a small
margin; image rows run downwards, so y is flipped here and only here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from scipy.spatial import Delaunay, QhullError

from clipswarm_gcs.formation.params import CONTOURS, DRAWINGS, ContourKind, DrawingKind
from clipswarm_gcs.formation.types import CANVAS

GLOW_SIGMA = 1.5
"""Spread of a light's glow (Gaussian sigma) in dot radii: at 96 px a halo ~3 px wide around a 3 px dot."""
GLOW_GAIN = 2.0
"""How much darker the blurred dots are made: a lone light's halo is mid grey one sigma out and gone by
three, as a light photographed at night bleeds into the sky around it; lights a few pixels apart merge
into a glowing line, as a dense show's do."""

ALPHA_FACTOR = 1.2
"""Alpha-shape radius in units of the robots' even spacing over their hull (see `_alpha_complex`)."""


@dataclass
class Drawings:
    """A batch of drawings and the hull/interior split that steps 8-9 need."""

    images: np.ndarray  # (n, size, size) uint8, 255 = white; a view into the drawer's buffer
    on_contour: np.ndarray  # (n, m) bool: robot lies on the drawn contour


def _alpha_complexes(points: np.ndarray, factor: float) -> list[tuple[np.ndarray, np.ndarray] | None]:
    """Each formation's alpha shape: its Delaunay triangles (t, 3) and bare edges (e, 2), or None when it has neither.

    Alpha is `factor` times the spacing the robots would have if spread evenly
    over their convex hull, so it follows the formation's size and robot
    count, not its density along the outline. As in Edelsbrunner's alpha
    complex, a triangle belongs when its circumradius is at most alpha, and an
    edge on its own when half its length is and its diametral circle is empty
    (no triangle beside it has an obtuse angle facing it). Without the bare
    edges a ring of robots, which is how every clean outline looks, would
    have no triangles and draw as scattered fragments.

    `points` is (n, m, 2): one Delaunay triangulation per formation, then the
    tests on all their triangles at once, as one set numbered across the
    batch (per formation, a dozen numpy calls on a hundred triangles cost
    more than the triangulation).
    """
    n, m, _ = points.shape
    triangulations = _triangulations(points)
    formation = [f for f in range(n) if triangulations[f] is not None]
    complexes: list[tuple[np.ndarray, np.ndarray] | None] = [None] * n
    if not formation:
        return complexes
    counts = np.array([len(triangulations[f]) for f in formation])
    starts = np.concatenate([[0], np.cumsum(counts)])
    simp = np.concatenate([triangulations[f] + f * m for f in formation])
    owner = np.repeat(np.arange(len(counts)), counts)
    across = _neighbours(simp)  # across[t, j]: the triangle beyond the edge facing vertex j
    flat = points.reshape(-1, 2)
    # slot j of a triangle: its vertex j and the edge facing it (vertices j+1, j+2)
    ends = np.stack([simp[:, [1, 2, 0]], simp[:, [2, 0, 1]]], axis=-1)  # (t, 3, 2)
    corner, p1, p2 = flat[simp], flat[ends[..., 0]], flat[ends[..., 1]]
    facing = np.linalg.norm(p2 - p1, axis=-1)  # (t, 3) length of the edge facing each vertex
    obtuse = ((p1 - corner) * (p2 - corner)).sum(-1) < 0
    u, v = p1[:, 0] - corner[:, 0], p2[:, 0] - corner[:, 0]
    cross = np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
    circumradius = facing.prod(axis=1) / np.maximum(2 * cross, 1e-12)
    area = np.array([cross[a:b].sum() for a, b in zip(starts[:-1], starts[1:])])  # each triangulation covers its hull
    alpha = (factor * np.sqrt(area / 2 / m))[owner]  # (t,)
    keep = circumradius <= alpha

    t, j = np.nonzero((across < 0) | (across > np.arange(len(simp))[:, None]))  # every edge once
    beyond = across[t, j]
    shared = beyond >= 0
    o = np.where(shared, beyond, t)
    jo = (across[o] == t[:, None]).argmax(axis=1)  # the same edge's slot in the triangle beyond
    attached = obtuse[t, j] | (shared & obtuse[o, jo])
    bare = (facing[t, j] <= 2 * alpha[t]) & ~attached & ~keep[t] & ~(shared & keep[o])
    kept, t, j = np.nonzero(keep)[0], t[bare], j[bare]
    kept_at, bare_at = np.searchsorted(kept, starts), np.searchsorted(t, starts)
    for g, f in enumerate(formation):
        triangles = simp[kept[kept_at[g]:kept_at[g + 1]]] - f * m
        edges = ends[t[bare_at[g]:bare_at[g + 1]], j[bare_at[g]:bare_at[g + 1]]] - f * m
        if len(triangles) or len(edges):
            complexes[f] = triangles, edges
    return complexes


def _triangulations(points: np.ndarray) -> list[np.ndarray | None]:
    """The Delaunay triangles (t, 3) of each of (n, m, 2) formations, None where the robots are collinear.

    OpenCV's Subdiv2D triangulates 70 points several times faster than
    scipy's Qhull, but in float32, and it can leave out thin triangles along
    the hull. So its triangulation is kept only where it is certainly the
    Delaunay one, tested for the whole batch at once: every robot a corner,
    every triangle turning the same way, every inner edge Delaunay with a
    margin (the corner beyond it clearly outside the triangle's circumcircle)
    and every outer edge on the hull (no robot beyond it). Formations that
    fail (robots on a common circle, as in a grid, coincident or collinear
    robots) go to Qhull as before, so the drawing is the same either way:
    where the triangulation is unique both find it, and where it is not,
    Qhull's is the one drawn.
    """
    n, m, _ = points.shape
    p32 = points.astype(np.float32)
    keys = p32.view(np.uint64)[..., 0]  # (n, m): x and y bits together, exact
    order = np.argsort(keys, axis=1, kind="stable")
    ranked = np.take_along_axis(keys, order, axis=1)
    # Subdiv2D's three outer corners lie a few times its box away: a box this big cuts off no hull triangle
    middle = np.round(p32.mean(axis=1)).astype(int)
    span = np.maximum(np.ptp(p32, axis=1).max(axis=1), 1e-12)
    reach = 100 * (span.astype(int) + 1)
    found: list[np.ndarray | None] = []
    doubtful = np.zeros(n, bool)
    for f in range(n):
        subdiv = cv2.Subdiv2D((middle[f, 0] - reach[f], middle[f, 1] - reach[f], 2 * reach[f], 2 * reach[f]))
        subdiv.insert(p32[f])
        corners = np.asarray(subdiv.getTriangleList(), np.float32).reshape(-1, 2).view(np.uint64).ravel()
        at = np.minimum(np.searchsorted(ranked[f], corners), m - 1)
        doubtful[f] = not (ranked[f, at] == corners).all()  # a corner that is no robot: never seen, but cheap
        found.append(order[f, at].reshape(-1, 3))
    counts = np.array([len(t) for t in found])
    doubtful |= counts == 0
    if counts.any():
        owner = np.repeat(np.arange(n), counts)
        simp = np.concatenate([t + f * m for f, t in enumerate(found)])
        x, y = points[..., 0].ravel(), points[..., 1].ravel()
        scale = (1e-9 * span.astype(float) ** 4)[owner]  # (t,) a margin, in units of the formation's size
        used = np.zeros(n * m, bool)
        used[simp] = True
        doubtful |= ~used.reshape(n, m).all(axis=1)
        a, b, c = simp.T
        turn = np.sign((x[b] - x[a]) * (y[c] - y[a]) - (y[b] - y[a]) * (x[c] - x[a]))
        first = np.concatenate([[0], np.cumsum(counts)])[owner]
        doubtful[owner[(turn == 0) | (turn != turn[first])]] = True
        across = _neighbours(simp)
        t, j = np.nonzero(across > np.arange(len(simp))[:, None])  # every inner edge once
        o = across[t, j]
        corners = simp[:, 0] + simp[:, 1] + simp[:, 2]
        beyond = corners[o] - corners[t] + simp[t, j]  # the corner of the triangle beyond
        dx, dy = x[simp[t]] - x[beyond, None], y[simp[t]] - y[beyond, None]  # (e, 3)
        lift = dx * dx + dy * dy
        inside = (lift[:, 0] * (dx[:, 1] * dy[:, 2] - dy[:, 1] * dx[:, 2])
                  + lift[:, 1] * (dx[:, 2] * dy[:, 0] - dy[:, 2] * dx[:, 0])
                  + lift[:, 2] * (dx[:, 0] * dy[:, 1] - dy[:, 0] * dx[:, 1])) * turn[t]
        doubtful[owner[t][inside > -scale[t]]] = True
        t, j = np.nonzero(across < 0)
        e0, e1, inner = simp[t, (j + 1) % 3], simp[t, (j + 2) % 3], simp[t, j]
        ex, ey = x[e1] - x[e0], y[e1] - y[e0]
        rx = points[owner[t], :, 0] - x[e0, None]  # (edges, m) every robot of the formation, from the edge
        ry = points[owner[t], :, 1] - y[e0, None]
        side = (ex[:, None] * ry - ey[:, None] * rx) * (ex * (y[inner] - y[e0]) - ey * (x[inner] - x[e0]))[:, None]
        doubtful[owner[t][((side < scale[t, None]) & (side != 0)).any(axis=1)]] = True
    for f in np.nonzero(doubtful)[0]:
        try:
            found[f] = Delaunay(points[f]).simplices
        except QhullError:
            found[f] = None
    return found


def _neighbours(simplices: np.ndarray) -> np.ndarray:
    """(t, 3): the triangle beyond the edge facing each vertex of each triangle, -1 on the boundary."""
    u, v = simplices[:, [1, 2, 0]].astype(np.int64), simplices[:, [2, 0, 1]]
    key = (np.minimum(u, v) * (simplices.max() + 1) + np.maximum(u, v)).ravel()
    order = np.argsort(key, kind="stable")
    pair = np.nonzero(key[order[1:]] == key[order[:-1]])[0]
    across = np.full(key.shape, -1)
    across[order[pair]], across[order[pair + 1]] = order[pair + 1] // 3, order[pair] // 3
    return across.reshape(-1, 3)


def _hull_loop(points: np.ndarray) -> np.ndarray:
    """Indices of the convex hull's vertices, in order.

    OpenCV's hull (fast: every drawing takes one) works in float32 and, where
    robots stand exactly on a straight edge (warm-start shapes, lights laid
    evenly on an outline), keeps some of them that lie a hair inside, so its
    polygon zigzags inwards: a 70-robot triangle laid on its own hull lost 1.5 %
    of its area in the judge's mask (IoU 0.982 -> 0.970). Where its polygon is
    not convex, the exact hull (`_exact_hull`) is taken instead.
    """
    loop = cv2.convexHull(points.astype(np.float32), returnPoints=False, clockwise=False).ravel()
    edges = np.diff(points[np.append(loop, loop[0])].astype(np.float64), axis=0)
    turns = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    return loop if (turns >= 0).all() else _exact_hull(points)


def _exact_hull(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain in float64, oriented as OpenCV's (clockwise=False) hull, collinear points left
    out."""
    p = np.asarray(points, np.float64)
    order = np.lexsort((p[:, 1], p[:, 0]))

    def chain(indices: np.ndarray) -> list[int]:
        kept: list[int] = []
        for i in indices:
            while len(kept) >= 2:
                (ax, ay), (bx, by) = p[kept[-1]] - p[kept[-2]], p[i] - p[kept[-1]]
                if ax * by - ay * bx > 0:
                    break
                kept.pop()
            kept.append(int(i))
        return kept[:-1]

    return np.array(chain(order) + chain(order[::-1]), np.intp)


def region_outline(px: np.ndarray, size: int, kind: ContourKind,
                   factor: float = ALPHA_FACTOR) -> tuple[np.ndarray, list[np.ndarray]]:
    """The region a formation's contour encloses, on a size x size pixel grid.

    `px` are the robots in pixel coordinates (col, row). Returns the filled
    region (uint8, 1 inside) and its outer outline(s) as fixed-point (4 fractional
    bits) pixel polygons ready for `cv2.polylines(..., shift=4)`. Holes of an
    alpha shape (gaps between sparse interior robots) are filled: a drawing
    shows the outline, not the interior.
    """
    complex_ = None if kind == "hull" else _alpha_complexes(px[None], factor)[0]
    return _region(px, np.round(px * 16).astype(np.int32), size, complex_)


def _region(px: np.ndarray, fixed: np.ndarray, size: int,
            complex_: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray, list[np.ndarray]]:
    """`region_outline` given the robots in fixed point too and the alpha complex (None: the hull)."""
    region = np.zeros((size, size), np.uint8)
    if complex_ is None:
        outlines = [fixed[_hull_loop(px)]]
        cv2.fillPoly(region, outlines, 1, shift=4)
        return region, outlines
    triangles, edges = complex_  # drawn as (k, 3 or 2, 2) arrays: OpenCV takes one as k polygons, with no lists
    if len(triangles):
        cv2.fillPoly(region, fixed[triangles], 1, shift=4)
    if len(edges):
        cv2.polylines(region, fixed[edges], False, 1, 1, shift=4)
    contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(region, contours, -1, 1, cv2.FILLED)
    return region, [c.reshape(-1, 2) * 16 for c in contours]


def contour_mask(points: np.ndarray, kind: ContourKind, res: int = 128, extent: float = 1.6) -> np.ndarray:
    """Filled region enclosed by a formation's contour, rasterised like `shapes.polygon_mask`.

    Points are in shape units (centred, area-normalised by the caller).
    """
    px = (points + extent) / (2 * extent) * res
    px[:, 1] = res - px[:, 1]
    return region_outline(px, res, kind)[0].astype(bool)


@dataclass(frozen=True)
class DrawerGeometry:
    """Where a drawer puts its ink: the canvas-to-pixel mapping and the sizes of dots, lines and glow.

    Public so that a twin of the drawing (`slope.SoftDrawing`, in torch) draws at the same places and
    sizes without reading the drawer's internals. `pixels` is plain arithmetic, so it maps numpy
    arrays and torch tensors alike.
    """

    size: int  # image side, pixels
    margin: float  # pixels between the image's edge and the canvas square
    scale: float  # pixels per canvas unit
    dot_radius: float  # radius of the disk whose coverage a dot's ink is (`DotStamp.disk`), pixels
    line: int  # outline width, pixels
    glow_sigma: float  # Gaussian sigma of a light's glow, pixels

    def pixels(self, x: Any, y: Any) -> tuple[Any, Any]:
        """Canvas x (right), y (up) -> pixel column, row (rows run downwards)."""
        return self.margin + x * self.scale, self.size - 1 - (self.margin + y * self.scale)


class Drawer:
    """Renders batches of formations at one image size into a reused buffer."""

    def __init__(self, size: int = 224, contour: ContourKind = "hull", canvas: float = CANVAS,
                 margin: float = 0.04, drawing: DrawingKind = "contour") -> None:
        if contour not in CONTOURS:
            raise ValueError(f"contour must be one of {CONTOURS}")
        if drawing not in DRAWINGS:
            raise ValueError(f"drawing must be one of {DRAWINGS}")
        self.size, self.contour, self.canvas, self.drawing = size, contour, canvas, drawing
        self.line = max(1, round(size / 112))
        radius = max(1, round(size / 90))
        self._dot = DotStamp(radius)
        self._geometry = DrawerGeometry(size=size, margin=margin * size, scale=(size - 1 - 2 * margin * size) / canvas,
                                        dot_radius=self._dot.disk, line=self.line, glow_sigma=GLOW_SIGMA * radius)
        self._buffer = np.empty((0, size, size), np.uint8)
        self._erode_kernel = np.ones((2 * self.line + 3,) * 2, np.uint8)

    @property
    def geometry(self) -> DrawerGeometry:
        """Where this drawer puts its ink, for a twin that must draw alike."""
        return self._geometry

    def to_pixels(self, positions: np.ndarray) -> np.ndarray:
        """Canvas units (x right, y up) -> pixel (col, row) floats."""
        return np.stack(self._geometry.pixels(positions[..., 0], positions[..., 1]), axis=-1)

    def to_canvas(self, px: np.ndarray) -> np.ndarray:
        """Pixel (col, row) floats -> canvas units; the inverse of `to_pixels`."""
        g = self._geometry
        pos = np.array(px, dtype=float)
        pos[..., 1] = self.size - 1 - pos[..., 1]
        return (pos - g.margin) / g.scale

    def draw(self, formations: np.ndarray) -> Drawings:
        """Draw (n, m, 2) formations; the returned images stay valid until the next call."""
        n, m, _ = formations.shape
        if len(self._buffer) < n:
            self._buffer = np.empty((n, self.size, self.size), np.uint8)
        images = self._buffer[:n]
        images.fill(255)
        on_contour = np.zeros((n, m), bool)
        px = self.to_pixels(formations)
        fixed = np.round(px * 16).astype(np.int32)
        complexes = _alpha_complexes(px, ALPHA_FACTOR) if self.contour == "alpha" else None
        rc = np.clip(np.round(px[..., ::-1]).astype(np.int64), 0, self.size - 1)  # (n, m, 2) row, col
        for i in range(n):
            if complexes is None:
                loop = _hull_loop(px[i])
                on_contour[i, loop] = True
                outlines = [fixed[i][loop]]
            else:
                region, outlines = _region(px[i], fixed[i], self.size, complexes[i])
                on_contour[i] = self._near_outline(region, rc[i])
            if self.drawing == "contour":
                cv2.polylines(images[i], outlines, True, 0, self.line, cv2.LINE_AA, shift=4)
        self._dot.stamp(images, px)
        if self.drawing == "lights":
            self._glow(images)
        return Drawings(images, on_contour)

    def outline_edges(self, formations: np.ndarray) -> list[np.ndarray]:
        """Each of (n, m, 2) formations' drawn outline as (e, 2) pairs of robot indices: the hull's edges, or the
        alpha shape's edges that bound its filled region (triangle edges of one triangle, and bare edges, but
        not those around a hole, which the drawing fills); none for lights. For a drawing's soft twin
        (`slope.SoftDrawing`), which needs the outline as segments between robots."""
        if self.drawing == "lights":
            return [np.zeros((0, 2), np.intp) for _ in formations]
        px = self.to_pixels(formations)
        if self.contour == "hull":
            return [np.stack([loop, np.roll(loop, -1)], 1) for loop in map(_hull_loop, px)]
        fixed = np.round(px * 16).astype(np.int32)
        found = []
        for p, f, complex_ in zip(px, fixed, _alpha_complexes(px, ALPHA_FACTOR)):
            if complex_ is None:
                found.append(np.zeros((0, 2), np.intp))
                continue
            triangles, bare = complex_
            sides = np.sort(triangles[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
            sides, count = np.unique(sides, axis=0, return_counts=True)
            edges = np.concatenate([sides[count == 1], bare]).astype(np.intp)
            region = _region(p, f, self.size, complex_)[0]
            a, b = p[edges[:, 0]], p[edges[:, 1]]
            normal = (b - a)[:, ::-1] * [1, -1] / np.maximum(np.linalg.norm(b - a, axis=1, keepdims=True), 1e-9)
            probes = np.clip(np.round((a + b) / 2 + 1.5 * np.stack([normal, -normal])).astype(int), 0, self.size - 1)
            inside = region[probes[..., 1], probes[..., 0]].astype(bool).all(axis=0)  # both sides filled: a hole's
            found.append(edges[~inside])
        return found

    def _glow(self, images: np.ndarray) -> None:
        """Give every dot a soft halo, in place: the dots blurred, darkened by `GLOW_GAIN`, where darker."""
        for image in images:
            halo = cv2.GaussianBlur(image, (0, 0), self._geometry.glow_sigma)
            halo = cv2.addWeighted(halo, GLOW_GAIN, halo, 0.0, 255.0 * (1 - GLOW_GAIN))  # 255 - gain * (255 - halo)
            np.minimum(image, halo, out=image)

    def _near_outline(self, region: np.ndarray, rc: np.ndarray) -> np.ndarray:
        """Robots (pixel row, col) within a couple of pixels of the region's edge: the ones the outline passes through."""
        inner = cv2.erode(region, self._erode_kernel)
        return inner[rc[:, 0], rc[:, 1]] == 0


class DotStamp:
    """Anti-aliased robot dots: each dot darkens a pixel by the share of it a disk covers, at the dot's sub-pixel
    position.

    A dot stamped at its rounded pixel jumps a whole pixel when a robot crosses a pixel's middle, so a
    drawing (and its score) is a step function of the positions: the search then climbs pixel-rounding
    luck. Coverage moves the ink continuously with the robot. The disk's area is that of the hard
    dot it replaces (5 pixels at radius 1, 96 px; 21 at radius 2, 224 px).
    """

    SUBSTEPS = 8
    """Sub-pixel positions per pixel and axis the coverage is tabulated for."""
    SUPERSAMPLE = 8
    """Samples per pixel and axis that estimate a pixel's coverage."""

    def __init__(self, radius: int) -> None:
        yy, xx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
        hard = int((xx**2 + yy**2 <= radius**2 + radius * 0.5).sum())  # pixels of the hard dot it replaces
        r = float(np.sqrt(hard / np.pi))
        self.disk = r  # the disk's radius, pixels
        half = int(np.ceil(r + 0.5))
        offsets = np.arange(-half, half + 1)
        q, s = self.SUBSTEPS, self.SUPERSAMPLE
        frac = (np.arange(q) + 0.5) / q - 0.5  # the dot's offset from its pixel centre, in [-0.5, 0.5)
        sub = (np.arange(s) + 0.5) / s - 0.5
        d = (offsets[:, None] + sub[None, :])[None] - frac[:, None, None]  # (q, k, s) sample offsets from the dot
        inside = d[:, None, :, None, :, None] ** 2 + d[None, :, None, :, None, :] ** 2 <= r * r  # qy qx ky kx sy sx
        ink = np.round(255 * (1 - inside.mean((-1, -2)))).astype(np.uint8)  # (q, q, k, k) ink levels
        # only the pixels a dot touches, padded with untouched ones (ink 255, a no-op under minimum)
        cells = int((ink < 255).sum((-1, -2)).max())
        self.rows = np.zeros((q, q, cells), np.int64)
        self.cols = np.zeros((q, q, cells), np.int64)
        self.ink = np.full((q, q, cells), 255, np.uint8)
        for i in range(q):
            for j in range(q):
                ky, kx = np.nonzero(ink[i, j] < 255)
                self.rows[i, j, :len(ky)], self.cols[i, j, :len(ky)] = offsets[ky], offsets[kx]
                self.ink[i, j, :len(ky)] = ink[i, j, ky, kx]

    def stamp(self, images: np.ndarray, px: np.ndarray) -> None:
        """Darken (n, s, s) C-contiguous images in place with a dot at every (n, m, 2) pixel (col, row) position."""
        if not images.flags.c_contiguous:
            raise ValueError("DotStamp.stamp draws into C-contiguous images only")
        n, m, _ = px.shape
        size = images.shape[-1]
        rc = px[..., ::-1]
        centre = np.floor(rc + 0.5)
        q = np.clip(((rc - centre + 0.5) * self.SUBSTEPS).astype(np.int64), 0, self.SUBSTEPS - 1)
        qy, qx = q[..., 0], q[..., 1]
        rows = centre[..., 0].astype(np.int64)[..., None] + self.rows[qy, qx]  # (n, m, cells)
        cols = centre[..., 1].astype(np.int64)[..., None] + self.cols[qy, qx]
        keep = (rows >= 0) & (rows < size) & (cols >= 0) & (cols < size)
        flat = (np.arange(n)[:, None, None] * size + rows) * size + cols
        np.minimum.at(images.reshape(-1), flat[keep], self.ink[qy, qx][keep])  # 1-d: numpy's fast path
