"""The paper's figures show the drawing the scorer saw: the contour drawing or the lights one, as the search drew."""

from __future__ import annotations

import numpy as np

from clipswarm_gcs.formation import figures
from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.types import Formation


def test_the_figures_draw_what_the_search_drew(tmp_path, monkeypatch):
    drawn = []

    class Recording(Drawer):
        def draw(self, formations):
            out = super().draw(formations)
            drawn.append((self.drawing, out.images[0].copy()))
            return out

    monkeypatch.setattr(figures, "Drawer", Recording)
    positions = np.array([[20.0, 20.0], [80.0, 20.0], [80.0, 80.0], [20.0, 80.0], [50.0, 50.0]])
    for params in ({"drawing": "lights"}, {"drawing": "contour"}, {}):  # {}: written before the lights drawing
        formation = Formation(positions=positions, prompt="a square", score=0.5, params=params, history=[0.5])
        figures.write_figures(tmp_path / str(len(drawn)), formation, {1: positions})

    assert [drawing for drawing, _ in drawn] == ["lights", "contour", "contour"]
    lights, contour = (Drawer(figures.FIGURE_PX, "hull", drawing=d).draw(positions[None]).images[0]
                       for d in ("lights", "contour"))
    np.testing.assert_array_equal(drawn[0][1], lights)
    np.testing.assert_array_equal(drawn[1][1], contour)
    assert not np.array_equal(lights, contour)
