"""Lights on the outline: after the search, re-place the robots along the contour it found.

CLIP scores a drawing, a contour line with dots, but a show's audience sees
only the lights: robots inside the outline, or long dark stretches of it, draw
no line in the sky. `outline_layout` keeps the outline's corners, spreads the
other robots evenly by arc length between them (giving up the weakest corners
where few robots could not light all stretches evenly), fills the inside evenly
with those the outline cannot hold at the minimum spacing, and re-places an
alpha shape's lights until they draw the outline they stand on
(`lay_on_outline` does the same on any outline). Which layout a show keeps is
the scorer's call, in `polish.py`; nothing here scores.

The outline is the one the scorer saw: render.py's `region_outline` (the hull,
or the alpha shape traced at `OUTLINE_PIXELS`) turned back into canvas units
(x right, y up). Tolerances and metrics measure lengths in units of the square
root of the area the outline encloses, so they compare across sizes.
"""

from __future__ import annotations

import functools
from dataclasses import replace
from typing import Sequence

import cv2
import numpy as np
from scipy.spatial import cKDTree

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.formation.params import ContourKind
from clipswarm_gcs.formation.render import Drawer, region_outline
from clipswarm_gcs.formation.shapes import SHAPES, polygon_mask
from clipswarm_gcs.formation.judge import JUDGE_EXTENT, JUDGE_RES, normalized_contour_mask
from clipswarm_gcs.formation.types import Formation

OUTLINE_PIXELS = 1024
"""Raster the outline is traced on: ~0.09 canvas units a pixel, far finer than the scorer's drawings."""
PIECE = 0.02
"""Pieces of an alpha outline enclosing less than this share of the largest one are left out: they are
dangling edges traced out and back (lines a pixel wide), not regions lights could outline."""
SIMPLIFY = 0.01
"""Douglas-Peucker tolerance (sqrt-area units) of a traced alpha outline. It removes the raster's pixel
steps; a circle simplified this way turns by at most ~22 degrees a vertex, below `CORNER_TURN`."""
CORNER_TURN = np.radians(30.0)
"""The outline turning by more than this within one even spacing either side of a vertex makes it a corner
that keeps a robot: an octagon's 45 degrees, a hexagon's corner that the search bevelled with two robots of
~30 each, and an alpha shape's rounded notches count; a simplified circle's vertices (see `SIMPLIFY`) and a
70-robot circle's hull (5 degrees a robot) do not."""
ON_OUTLINE = 0.05
"""A robot within this distance (sqrt-area units) of the outline lights it."""
EVEN_STRETCH = 1.3
"""The darkest gap (over the even spacing) a corner may leave: the project's bar for an even layout. Weaker corners give up
their robot (`_even_ring`) where keeping them all would leave a darker one."""
CORNER_MERGE = 0.5
"""Corners closer than this share of the even spacing (outline length over robots) keep one robot between
them: a sharp tip traced on the raster has two vertices a pixel apart, and a robot on each would waste one."""
SETTLE_ROUNDS = 3
"""Most rounds of re-placing the robots on the outline they draw (`outline_layout`)."""
FILL_SHRINK = 0.97
"""Each try of the interior fill shrinks the hexagonal lattice's pitch by this factor."""
FINE_JUDGE = 4
"""How much finer than the evaluation's judge `true_shape_iou` rasterises (see there)."""
IOU_RESOLUTION = 0.003
"""IoU differences this small are `true_shape_iou`'s raster, not the shape: one hull with 20 more robots on
its edges reads up to 0.003 apart from itself (0.0009 standard deviation, the bench's 42 hull formations)."""
LAYOUTS: tuple[str, ...] = ("outline", "found")
"""`--layout`: re-place the robots along the contour found (`polish.choose_layout`), or keep the search's
formation."""

Outline = Sequence[np.ndarray]
"""Closed polygons (k, 2) in canvas units: one for a hull, one per piece of an alpha shape."""


class LayoutError(ValueError):
    """The robots cannot be re-placed: no outline to place them on, no room for them at the spacing, or no
    outline of their own that they settle on."""


def check_layout(layout: str) -> None:
    """An unknown `--layout` is a user error naming the known ones."""
    if layout not in LAYOUTS:
        raise UserError(f"unknown layout {layout!r}; use one of: {', '.join(LAYOUTS)}")


# --------------------------------------------------------------------------- outline geometry

def formation_outline(positions: np.ndarray, contour: ContourKind) -> list[np.ndarray]:
    """The contour a formation's drawing shows, as closed polygons in canvas units.

    A hull is the robots' own (its vertices are robots, to 1/16 of a pixel):
    lights kept on its every vertex draw it exactly, and simplifying it would
    cut corners the search bevelled. An alpha shape's traced outline is
    simplified (`SIMPLIFY`), so that its length is its shape's, not that of
    the raster's pixel steps, and a pixel-wide spike to a robot folds into one
    vertex.
    """
    drawer = Drawer(OUTLINE_PIXELS, contour)
    _, outlines = region_outline(drawer.to_pixels(np.asarray(positions, float)), OUTLINE_PIXELS, contour)
    loops = [drawer.to_canvas(o.reshape(-1, 2) / 16) for o in outlines]
    largest = max((_area(loop) for loop in loops), default=0.0)
    loops = [loop for loop in loops if largest > 0 and _area(loop) >= PIECE * largest]
    return loops if contour == "hull" else [_simplified(loop, SIMPLIFY * outline_unit(loops)) for loop in loops]


def _loops(outline: Outline | np.ndarray) -> list[np.ndarray]:
    """One polygon or several, as a list of float arrays."""
    if isinstance(outline, np.ndarray) and outline.ndim == 2:
        return [outline.astype(float)]
    return [np.asarray(loop, float) for loop in outline]


def _area(loop: np.ndarray) -> float:
    x, y = loop.T
    return abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1))) / 2


def outline_unit(loops: list[np.ndarray]) -> float:
    """The outline's length unit: the square root of the area it encloses."""
    return float(np.sqrt(sum(_area(loop) for loop in loops)))


def _simplified(loop: np.ndarray, epsilon: float) -> np.ndarray:
    """Douglas-Peucker: the loop's fewest vertices that keep it within `epsilon`."""
    simple = cv2.approxPolyDP(loop.astype(np.float32).reshape(-1, 1, 2), epsilon, True).reshape(-1, 2)
    return simple.astype(float) if len(simple) >= 3 else loop


def arc_lengths(loop: np.ndarray) -> np.ndarray:
    """Arc length at every vertex and, last, the loop's whole length."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.roll(loop, -1, axis=0) - loop, axis=1))])


def _at_arc(loop: np.ndarray, cum: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths `s` (taken modulo the length) along a closed loop."""
    s = np.asarray(s, float) % cum[-1]
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(loop) - 1)
    t = ((s - cum[i]) / np.maximum(cum[i + 1] - cum[i], 1e-12))[:, None]
    return loop[i] * (1 - t) + np.roll(loop, -1, axis=0)[i] * t


def points_along(outline: Outline | np.ndarray, count: int) -> np.ndarray:
    """`count` points evenly spaced by arc length along the whole outline, each loop its share."""
    loops = _loops(outline)
    cums = [arc_lengths(loop) for loop in loops]
    step = sum(cum[-1] for cum in cums) / count
    return np.vstack([_at_arc(loop, cum, np.arange(0.0, cum[-1], step)) for loop, cum in zip(loops, cums)])


def _nearest_on(points: np.ndarray, loop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each point's distance to a closed loop and the arc length of its nearest point on it."""
    a, d = loop, np.roll(loop, -1, axis=0) - loop
    t = np.clip(np.einsum("psk,sk->ps", points[:, None] - a[None], d) / np.maximum((d * d).sum(1), 1e-12), 0, 1)
    dist = np.linalg.norm(a[None] + t[..., None] * d[None] - points[:, None], axis=-1)
    j = dist.argmin(axis=1)
    rows = np.arange(len(points))
    return dist[rows, j], arc_lengths(loop)[j] + t[rows, j] * np.linalg.norm(d[j], axis=1)


def distance_to_outline(points: np.ndarray, outline: Outline | np.ndarray) -> np.ndarray:
    """Each point's distance to the nearest loop of the outline (canvas units)."""
    return np.min([_nearest_on(np.asarray(points, float), loop)[0] for loop in _loops(outline)], axis=0)


def _inside(points: np.ndarray, loops: list[np.ndarray]) -> np.ndarray:
    """Points inside the outline (even-odd over all loops; outer outlines do not nest)."""
    inside = np.zeros(len(points), bool)
    x, y = points[:, :1], points[:, 1:]
    for loop in loops:
        (x0, y0), (x1, y1) = loop.T[:, None], np.roll(loop, -1, axis=0).T[:, None]
        crosses = (y0 > y) != (y1 > y)
        at = x0 + (y - y0) * (x1 - x0) / np.where(y1 == y0, 1e-12, y1 - y0)
        inside ^= (crosses & (x < at)).sum(axis=1) % 2 == 1
    return inside


def _least_distance(points: np.ndarray) -> float:
    """The closest two points' distance (inf for fewer than two)."""
    return float(cKDTree(points).query(points, k=2)[0][:, 1].min()) if len(points) > 1 else np.inf


# --------------------------------------------------------------------------- metrics

def true_shape_iou(positions: np.ndarray, shape: str, contour: ContourKind = "hull") -> float:
    """IoU of the formation's contour with the vocabulary shape, equal area and upright: the evaluation's judge
    (`judge.contour_ious`) on a grid `FINE_JUDGE` times finer.

    The judge's own grid (`JUDGE_RES`) reads one polygon differently by the
    robots it passes through: the same hull with 20 more robots placed on its
    edges moves its IoU by 0.0035 (standard deviation, up to 0.016, over the
    bench's 42 hull formations), as much as laying lights evenly on it changes.
    At 4x that is 0.0009 (at most `IOU_RESOLUTION`), so found and re-laid
    formations compare on their shapes.
    """
    res = JUDGE_RES * FINE_JUDGE
    mask = normalized_contour_mask(np.asarray(positions, float), contour, res, trace=256 * FINE_JUDGE)
    return 1.0 - shape_distance(mask, _fine_shape_mask(shape))


@functools.cache
def _fine_shape_mask(shape: str) -> np.ndarray:
    return polygon_mask(SHAPES[shape].polygon, JUDGE_RES * FINE_JUDGE, JUDGE_EXTENT)


def shape_region(outline: Outline) -> np.ndarray:
    """The region an outline encloses, centred on its centroid and scaled to area 1 (turns count), on
    `true_shape_iou`'s grid: its shape alone, to compare by `shape_distance`."""
    loops = _loops(outline)
    res, areas = JUDGE_RES * FINE_JUDGE, np.array([_area(loop) for loop in loops])
    centroids = np.array([_centroid(loop) for loop in loops])
    centre, scale = areas @ centroids / areas.sum(), 1.0 / np.sqrt(areas.sum())
    region = np.zeros((res, res), np.uint8)
    for loop in loops:
        px = ((loop - centre) * scale + JUDGE_EXTENT) / (2 * JUDGE_EXTENT) * res
        px[:, 1] = res - px[:, 1]
        cv2.fillPoly(region, [np.round(px * 16).astype(np.int32)], 1, shift=4)
    return region.astype(bool)


def shape_distance(a: np.ndarray, b: np.ndarray) -> float:
    """1 - IoU of two `shape_region`s (or any two masks of one grid): how far apart two outlines' shapes
    are as `true_shape_iou` sees shapes. IoU's complement is a metric, so two outlines this far apart
    differ by at most this in IoU with any third shape."""
    return 1.0 - float((a & b).sum() / max((a | b).sum(), 1))


def _centroid(loop: np.ndarray) -> np.ndarray:
    x, y = loop.T
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    return np.array([(x + np.roll(x, -1)) @ cross, (y + np.roll(y, -1)) @ cross]) / (3 * cross.sum())


def _on_outline(positions: np.ndarray, loops: list[np.ndarray], tol: float) -> tuple[np.ndarray, np.ndarray,
                                                                                   np.ndarray]:
    """(robot lights the outline, index of its nearest loop, arc length there) for every robot."""
    dist, arc = zip(*(_nearest_on(np.asarray(positions, float), loop) for loop in loops))
    dist, arc = np.stack(dist), np.stack(arc)
    nearest = dist.argmin(axis=0)
    rows = np.arange(dist.shape[1])
    return dist[nearest, rows] <= tol * outline_unit(loops), nearest, arc[nearest, rows]


def on_outline_share(positions: np.ndarray, outline: Outline | np.ndarray, tol: float = ON_OUTLINE) -> float:
    """Share of the robots within `tol` (sqrt-area units) of the outline: the lights that draw it."""
    return float(_on_outline(positions, _loops(outline), tol)[0].mean())


def largest_dark_stretch(positions: np.ndarray, outline: Outline | np.ndarray, tol: float = ON_OUTLINE) -> float:
    """The longest stretch of outline between two neighbouring lights, over the even spacing of those lights.

    Lights are the robots within `tol` of the outline; even spacing is the
    outline's length over their number, so the lights evenly spread give 1 and
    a piece of outline with no light on it counts whole. No light: inf.
    """
    loops = _loops(outline)
    on, nearest, arc = _on_outline(positions, loops, tol)
    if not on.any():
        return np.inf
    lengths = [arc_lengths(loop)[-1] for loop in loops]
    largest = 0.0
    for i, length in enumerate(lengths):
        s = np.sort(arc[on & (nearest == i)])
        gaps = np.diff(s, append=s[0] + length) if len(s) else [length]
        largest = max(largest, float(np.max(gaps)))
    return largest / (sum(lengths) / on.sum())


# --------------------------------------------------------------------------- the layout

def _turns(loop: np.ndarray) -> np.ndarray:
    """How far the direction turns at each vertex, in radians (0: straight on), either way."""
    d_in, d_out = loop - np.roll(loop, 1, axis=0), np.roll(loop, -1, axis=0) - loop
    cos = (d_in * d_out).sum(1) / np.maximum(np.linalg.norm(d_in, axis=1) * np.linalg.norm(d_out, axis=1), 1e-12)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def _ranked_corners(loops: list[np.ndarray], apart: float, window: float) -> list[tuple[int, int]]:
    """The outline's corners as (loop, vertex), each loop's sharpest first (one a loop), then the rest sharpest first.

    A vertex is a corner when the outline turns by more than `CORNER_TURN`
    within `window` (arc length) either side of it, so that a corner the
    search bevelled with two robots, each turning by less, counts with both
    its vertices; and when it is at least `apart` from every sharper corner.
    A loop with no such vertex has its sharpest one, so every stretch of
    outline starts at one of the outline's own vertices.
    """
    turns = [_turns(loop) for loop in loops]
    sharp = []
    for i, (loop, t) in enumerate(zip(loops, turns)):
        cum = arc_lengths(loop)
        along = np.abs(cum[:-1, None] - cum[None, :-1])
        near = np.minimum(along, cum[-1] - along) <= window
        sharp += [(-t[v], i, int(v)) for v in np.nonzero(near @ t > CORNER_TURN)[0]]
    ranked: list[tuple[int, int]] = []
    for _, i, v in sorted(sharp):
        if all(np.linalg.norm(loops[i][v] - loops[j][w]) >= apart for j, w in ranked):
            ranked.append((i, v))
    firsts = [next((c for c in ranked if c[0] == i), (i, int(t.argmax()))) for i, t in enumerate(turns)]
    return firsts + [c for c in ranked if c not in firsts]


def _stretches(loops: list[np.ndarray], corners: list[tuple[int, int]]) -> list[tuple[int, float, float]]:
    """(loop, arc length where it starts, length) of every stretch of outline between neighbouring corners."""
    out = []
    for i, loop in enumerate(loops):
        cum = arc_lengths(loop)
        c = np.sort(cum[[v for j, v in corners if j == i]])
        out += [(i, float(a), float(b - a)) for a, b in zip(c, np.append(c[1:], c[0] + cum[-1]))]
    return out


def _even_ring(loops: list[np.ndarray], ranked: list[tuple[int, int]], count: int) -> list[np.ndarray]:
    """`count` robots on the outline (`_spread_on`) at its sharpest corners that let them light it evenly.

    Every corner kept splits the outline into stretches that cannot share
    robots, so with few robots one can leave a stretch darker than the rest
    (8 robots on a diamond whose hull has 7 vertices). Corners then give up
    their robot one at a time, each time the one whose loss shrinks the lit
    area least (the weakest bump first), until no gap between neighbouring
    lights is longer than `EVEN_STRETCH` times their mean; if none gets there,
    the corners that leave the least dark gap win.
    """
    corners = ranked[:count]
    best = ring = _spread_on(loops, corners, count)
    best_dark = _dark(ring)
    while best_dark > EVEN_STRETCH and len(corners) > len(loops):
        tries = [corners[:k] + corners[k + 1:] for k in range(len(loops), len(corners))]
        rings = [_spread_on(loops, kept, count) for kept in tries]
        k = int(np.argmax([sum(map(_area, r)) for r in rings]))
        corners, ring = tries[k], rings[k]
        if _dark(ring) < best_dark:
            best, best_dark = ring, _dark(ring)
    return best


def _dark(ring: list[np.ndarray]) -> float:
    """The longest gap between neighbouring lights of a ring (one closed polygon per loop), over the mean gap."""
    gaps = np.concatenate([np.linalg.norm(np.roll(r, -1, axis=0) - r, axis=1) for r in ring])
    return float(gaps.max() / gaps.mean())


def _share_gaps(lengths: np.ndarray, count: int) -> np.ndarray:
    """Split `count` gaps among stretches, at least one each, always to the one whose gaps are longest.

    This highest-averages (D'Hondt) apportionment is proportional to length
    and, unlike largest remainders, minimises the longest gap, which is the
    dark stretch the audience sees.
    """
    gaps = np.ones(len(lengths), int)
    for _ in range(count - len(lengths)):
        gaps[np.argmax(lengths / gaps)] += 1
    return gaps


def _spread_on(loops: list[np.ndarray], corners: list[tuple[int, int]], count: int) -> list[np.ndarray]:
    """`count` robots on the outline, per loop in order along it: one on every corner, the rest evenly by arc
    length between corners."""
    cums = [arc_lengths(loop) for loop in loops]
    stretches = _stretches(loops, corners)
    gaps = _share_gaps(np.array([length for _, _, length in stretches]), count)
    placed = [(i, _at_arc(loops[i], cums[i], a + np.arange(g) * length / g))
              for (i, a, length), g in zip(stretches, gaps)]
    return [np.vstack([points for j, points in placed if j == i]) for i in range(len(loops))]


def _hex_lattice(lo: np.ndarray, hi: np.ndarray, pitch: float) -> np.ndarray:
    """A hexagonal lattice of `pitch` covering the box, centred on it (symmetric shapes fill symmetrically)."""
    centre, row = (lo + hi) / 2, pitch * np.sqrt(3) / 2
    nx, ny = int(np.ceil((hi - lo)[0] / 2 / pitch)) + 1, int(np.ceil((hi - lo)[1] / 2 / row)) + 1
    r, c = np.mgrid[-ny:ny + 1, -nx:nx + 1]
    return centre + np.stack([(c + (r % 2) / 2) * pitch, r * row], axis=-1).reshape(-1, 2)


def _fill(loops: list[np.ndarray], ring: np.ndarray, count: int, spacing: float) -> np.ndarray:
    """`count` robots evenly inside the outline, at least `spacing` from each other and from the ring.

    The coarsest hexagonal lattice (pitch from the area each robot would have,
    shrinking to `spacing`) with room for them wins; farthest-point selection
    then picks the `count` of its points that spread furthest from the ring
    and from each other. Lattice points keep half a spacing from the outline
    line, so none looks like a light on it.
    """
    if count == 0:
        return np.empty((0, 2))
    every = np.vstack(loops)
    lo, hi = every.min(axis=0), every.max(axis=0)
    start = max(spacing, np.sqrt(2 * outline_unit(loops) ** 2 / (np.sqrt(3) * count)))
    pitches = [*start * FILL_SHRINK ** np.arange(int(np.log(spacing / start) / np.log(FILL_SHRINK)) + 1), spacing]
    ring_tree = cKDTree(ring)
    for pitch in pitches:
        points = _hex_lattice(lo, hi, pitch)
        points = points[_inside(points, loops)]
        if len(points):
            points = points[distance_to_outline(points, loops) >= spacing / 2]
        far = ring_tree.query(points)[0]
        points, far = points[far >= spacing], far[far >= spacing]
        if len(points) >= count:
            chosen = []
            for _ in range(count):
                chosen.append(int(np.argmax(far)))
                far = np.minimum(far, np.linalg.norm(points - points[chosen[-1]], axis=1))
            return points[chosen]
    raise LayoutError(f"{count} robots do not fit inside the outline at spacing {spacing:.3g} canvas units")


def outline_layout(positions: np.ndarray, contour: ContourKind, spacing: float = 0.0) -> np.ndarray:
    """The robots re-placed along the formation's own contour: corners kept, the rest evenly between them.

    `spacing` (canvas units) is the least distance any two robots keep: the
    outline takes as many robots as it holds at that spacing (fewer where two
    parts of it pass close), and the rest fill its inside evenly. Returns
    (m, 2) canvas positions, those on the outline first, in order along it;
    deterministic. Raises `LayoutError` when there is no outline or no room,
    or when the lights never settle on an outline of their own.

    Lights on a hull draw that hull. Lights spread evenly along an alpha
    outline need not draw it: where the outline has a notch sharper than the
    alpha radius allows robots that close together, their alpha shape bridges
    it, and the robot at the notch is off the outline they draw. So the
    robots are re-placed again on the outline they draw, up to
    `SETTLE_ROUNDS` times, until every light is on it and it is no darker
    than the one they were placed on (or `EVEN_STRETCH`): one round for a
    hull, rarely more than two for an alpha shape, each blunting such notches
    a little.
    """
    return lay_on_outline(formation_outline(positions, contour), len(positions), contour, spacing)


def lay_on_outline(loops: Outline, robots: int, contour: ContourKind, spacing: float = 0.0) -> np.ndarray:
    """`robots` robots laid on a given outline by `outline_layout`'s rules, settled on the outline they draw.

    The outline need not be a formation's own: `polish.polish_layout` lays
    robots on moved copies of one, so every formation it tries is lit the way
    `outline_layout` lights a found one.
    """
    loops = _loops(loops)
    for _ in range(SETTLE_ROUNDS):
        laid, lights = _laid_on(loops, robots, spacing)
        own = formation_outline(laid, contour)
        planned = max(EVEN_STRETCH, largest_dark_stretch(laid, loops))
        if _on_outline(laid[:lights], own, ON_OUTLINE)[0].all() and largest_dark_stretch(laid, own) <= planned:
            return laid
        loops = own
    raise LayoutError(f"the robots re-placed on the {contour} outline do not settle on an outline of their own "
                      f"in {SETTLE_ROUNDS} rounds")


def relaid(formation: Formation, robots: int, spacing: float = 0.0) -> Formation:
    """The same shape lit by `robots` robots, laid on the formation's own outline by `lay_on_outline`'s
    rules (`spacing` in canvas units): what a show re-draws when vehicles drop out."""
    contour = formation.contour
    positions = lay_on_outline(formation_outline(formation.positions, contour), robots, contour, spacing)
    return replace(formation, positions=positions)


def outline_corners(loops: Outline, robots: int, spacing: float = 0.0) -> list[tuple[int, int]]:
    """The corners (loop, vertex) that keep a robot when `robots` robots light the outline, sharpest first.

    Corners closer than `CORNER_MERGE` of the even spacing (or than `spacing`)
    merge, and a vertex is a corner by how far the outline turns within one
    even spacing either side of it (`_ranked_corners`).
    """
    loops = _loops(loops)
    length = sum(arc_lengths(loop)[-1] for loop in loops)
    return _ranked_corners(loops, max(spacing, CORNER_MERGE * length / robots), length / robots)[:robots]


def _laid_on(loops: list[np.ndarray], robots: int, spacing: float) -> tuple[np.ndarray, int]:
    """One round of `lay_on_outline`: the robots placed on the outline and how many of them light it."""
    if not loops or sum(map(_area, loops)) <= 0:
        raise LayoutError("the formation's contour encloses no area")
    length = sum(arc_lengths(loop)[-1] for loop in loops)
    ranked = outline_corners(loops, robots, spacing)
    count = max(len(loops), min(robots, int(length / spacing) if spacing > 0 else robots))
    while True:
        ring = np.vstack(_even_ring(loops, ranked, count))
        if count == len(loops) or _least_distance(ring) >= spacing:
            return np.vstack([ring, _fill(loops, ring, robots - count, spacing)]), count
        count -= 1


def search_spacing(formation: Formation) -> float:
    """The least distance the search kept between robots, in canvas units (its `spacing` is a share of the span)."""
    return float(formation.params.get("spacing", 0.0)) * float(np.ptp(formation.positions, axis=0).max())
