"""The drawer's contours: a hull, or an alpha shape that follows concave outlines, drawn robots and all."""

import numpy as np
import pytest
from scipy.spatial import Delaunay

from clipswarm_gcs.formation import render
from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.shapes import SHAPES, place, sample_formation
from clipswarm_gcs.formation.judge import contour_ious

NAMES = list(SHAPES)


def _ring(name: str, robots: int = 70, on_contour: float = 1.0, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return place(sample_formation(SHAPES[name], robots, rng, on_contour=on_contour), 70.0, np.full(2, 50.0))


@pytest.mark.parametrize("name", ["star", "house", "cross", "letter T", "crescent"])
@pytest.mark.parametrize("on_contour", [1.0, 0.4])
def test_alpha_contour_of_robots_on_a_concave_outline_is_that_outline(name, on_contour):
    """A hollow ring (every robot on the outline, as every warm start and clean drawing is) has no
    small Delaunay triangles; its alpha shape is its edges, so it must still draw as the polygon."""
    ring = _ring(name, on_contour=on_contour)[None]
    ious, hull = contour_ious(ring, "alpha")[0], contour_ious(ring, "hull")[0]
    print(f"{name} ({on_contour:.0%} on the outline): alpha IoU {ious[NAMES.index(name)]:.3f}, "
          f"hull IoU {hull[NAMES.index(name)]:.3f}")
    assert NAMES[int(ious.argmax())] == name
    assert ious[NAMES.index(name)] > max(0.8, hull[NAMES.index(name)])


def test_every_robot_of_a_ring_is_on_its_alpha_contour_and_interior_robots_are_not():
    ring = _ring("star")
    inside = place(np.random.default_rng(1).normal(0, 0.05, (10, 2)), 5.0, np.full(2, 50.0))
    drawings = Drawer(96, "alpha").draw(np.concatenate([ring, inside])[None])
    assert drawings.on_contour[0, :70].mean() > 0.95
    assert not drawings.on_contour[0, 70:].any()
    assert (drawings.images[0] < 128).mean() > 0.02  # ink: outline and dots


def test_robots_far_apart_draw_as_their_hull():
    """Three robots have no alpha shape at any radius smaller than their spread: the drawer falls back to the hull."""
    three = np.array([[[10.0, 10.0], [90.0, 10.0], [50.0, 90.0]]])
    alpha, hull = Drawer(96, "alpha").draw(three), Drawer(96, "hull").draw(three)
    assert alpha.on_contour.all() and hull.on_contour.all()
    np.testing.assert_array_equal(alpha.images, hull.images)


@pytest.mark.parametrize("contour", ["hull", "alpha"])
def test_a_lights_drawing_is_the_robots_glowing_and_no_contour_line(contour):
    """Ink only within a glow's reach of a robot: none along the contour between robots far apart."""
    robots = place(SHAPES["square"].polygon, 70.0, np.full(2, 50.0))[None]  # 4 corners, 70 units apart
    drawer = Drawer(96, contour, drawing="lights")
    lights, drawn = drawer.draw(robots), Drawer(96, contour).draw(robots)
    ink = np.argwhere(lights.images[0] < 250)  # (row, col)
    px = drawer.to_pixels(robots[0])[:, ::-1]
    nearest = np.linalg.norm(ink[:, None] - px[None], axis=-1).min(axis=1)
    assert nearest.max() <= 6  # 3 glow sigmas of 1.5 px, and the dot
    image = lights.images[0]
    assert ((image > 0) & (image < 250)).sum() > (image == 0).sum()  # each dot's glow is wider than the dot
    assert (drawn.images[0] < 128).sum() > (lights.images[0] < 128).sum()  # the contour line is gone
    np.testing.assert_array_equal(lights.on_contour, drawn.on_contour)


def test_a_dot_moves_with_its_robot_by_fractions_of_a_pixel():
    """A dot's ink follows its robot: its centre of ink moves with the robot by tenths of a pixel, within about the
    coverage table's 1/8 pixel, where a dot stamped at the rounded pixel would jump from 0 to 1 pixel at once."""
    drawer = Drawer(96, "hull", drawing="lights")
    steps = np.linspace(0.0, 1.0, 11)
    step = steps / drawer.geometry.scale
    robots = np.array([[40.0, 40.0], [60.0, 40.0], [50.0, 60.0]]) + step[:, None, None] * [1, 0]
    stamp = render.DotStamp(1)
    centres = []
    for formation in robots:
        image = np.full((1, 96, 96), 255, np.uint8)
        stamp.stamp(image, drawer.to_pixels(formation)[None])
        ink = 255.0 - image[0]
        rows, cols = np.mgrid[:96, :96]
        near = np.abs(cols - drawer.to_pixels(formation)[0, 0]) < 4  # the first robot's dot only
        near &= np.abs(rows - drawer.to_pixels(formation)[0, 1]) < 4
        centres.append((cols * ink * near).sum() / (ink * near).sum())
        assert abs((ink * near).sum() / 255 - 5) < 0.2  # as much ink as the 5-pixel dot it replaces
    moved = np.array(centres) - centres[0]
    np.testing.assert_allclose(moved, steps, atol=0.15)
    assert (np.diff(moved) >= 0.0).all() and (np.diff(moved) > 0.0).sum() >= 8


@pytest.mark.parametrize("size,margin", [(96, 0.04), (224, 0.1)])
def test_the_drawers_geometry_maps_canvas_points_as_to_pixels_does(size, margin):
    """The public geometry (what the soft twin of a drawing reads) is the drawer's own mapping: the canvas's
    corners land `margin` in from the image's edges, y up becomes rows down, and every point goes where
    `to_pixels` puts it."""
    drawer = Drawer(size, margin=margin)
    g = drawer.geometry
    points = np.random.default_rng(0).uniform(0.0, 100.0, (50, 2))
    np.testing.assert_allclose(np.stack(g.pixels(points[:, 0], points[:, 1]), -1), drawer.to_pixels(points))
    inset = margin * size
    np.testing.assert_allclose(g.pixels(0.0, 0.0), (inset, size - 1 - inset))
    np.testing.assert_allclose(g.pixels(100.0, 100.0), (size - 1 - inset, inset))
    np.testing.assert_allclose(drawer.to_canvas(drawer.to_pixels(points)), points)
    assert (g.size, g.line) == (drawer.size, drawer.line)


def test_a_hull_through_robots_on_its_edges_is_convex():
    """Robots standing exactly on a triangle's edges (an even layout, a warm start) must not make its hull
    zigzag inwards: OpenCV's float32 hull keeps some of them, the exact one does not."""
    corners = place(SHAPES["triangle"].polygon, 70.0, np.full(2, 50.0))
    t = np.linspace(0.0, 1.0, 24, endpoint=False)
    edges = [a + (b - a) * t[:, None] for a, b in zip(corners, np.roll(corners, -1, axis=0))]
    robots = Drawer(96, "hull").to_pixels(np.concatenate(edges))
    loop = render._hull_loop(robots)
    p = robots[loop]
    e = np.diff(np.vstack([p, p[:1]]), axis=0)
    turns = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    assert (turns >= 0).all()
    assert len(loop) <= 24 * 3 and {0, 24, 48} <= set(loop.tolist())


def test_an_unknown_drawing_is_refused():
    with pytest.raises(ValueError, match="drawing must be one of"):
        Drawer(96, "hull", drawing="neon")


def _awkward_batch(robots: int = 70) -> np.ndarray:
    """Random robots, robots clipped onto the canvas edges, coincident ones, a grid and a ring (cocircular)."""
    rng = np.random.default_rng(4)
    uniform = rng.uniform(0, 100, (24, robots, 2))
    clipped = np.clip(rng.normal(50, 40, (8, robots, 2)), 0, 100)
    clipped[:, :3] = clipped[:, 3:4]
    side = int(np.ceil(np.sqrt(robots)))
    grid = (np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:robots] * 80 / (side - 1) + 10)
    angle = np.arange(robots) * 2 * np.pi / robots
    ring = 50 + 40 * np.c_[np.cos(angle), np.sin(angle)]
    shapes = np.stack([_ring(name, robots, on_contour=0.6, seed=k) for k, name in enumerate(NAMES[:6])])
    return np.concatenate([uniform, clipped, grid[None], ring[None], shapes])


def _qhull_only(points: np.ndarray) -> list:
    found = []
    for p in points:
        try:
            found.append(render.Delaunay(p).simplices)
        except render.QhullError:
            found.append(None)
    return found


@pytest.mark.parametrize("size", [96, 224])
@pytest.mark.parametrize("robots", [70, 8])
def test_alpha_drawings_are_those_of_qhulls_triangulation(size, robots, monkeypatch):
    """The fast triangulation (OpenCV's Subdiv2D) is kept only where it is the Delaunay one, so a drawing
    is pixel for pixel the one Qhull's triangulation gives (the drawer used Qhull alone before)."""
    formations = _awkward_batch(robots)
    fast = Drawer(size, "alpha").draw(formations)
    images, on_contour = fast.images.copy(), fast.on_contour.copy()
    monkeypatch.setattr(render, "_triangulations", _qhull_only)
    slow = Drawer(size, "alpha").draw(formations)
    np.testing.assert_array_equal(images, slow.images)
    np.testing.assert_array_equal(on_contour, slow.on_contour)


def test_qhull_triangulates_only_the_formations_subdiv_may_have_got_wrong(monkeypatch):
    calls = []
    monkeypatch.setattr(render, "Delaunay", lambda p: calls.append(len(p)) or Delaunay(p))
    px = Drawer(96).to_pixels(_awkward_batch())
    uniform, grid_and_ring = px[:24], px[32:34]  # random robots are in general position; a grid and a ring are not
    found = render._triangulations(uniform)
    assert len(calls) <= 3
    calls.clear()
    render._triangulations(grid_and_ring)
    assert len(calls) == 2
    for points, triangles in zip(uniform, found):
        assert {tuple(sorted(t)) for t in triangles} == {tuple(sorted(t)) for t in Delaunay(points).simplices}


def test_a_batch_draws_as_its_formations_one_by_one():
    formations = _awkward_batch()[::3]
    drawer = Drawer(96, "alpha")
    batch = drawer.draw(formations)
    images, on_contour = batch.images.copy(), batch.on_contour.copy()
    for f, formation in enumerate(formations):
        alone = drawer.draw(formation[None])
        np.testing.assert_array_equal(alone.images[0], images[f])
        np.testing.assert_array_equal(alone.on_contour[0], on_contour[f])
