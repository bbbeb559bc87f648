"""The scorer's training silhouettes: real icons through svgelements and OpenCV, the drawable rule, the merge."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "scripts"))

import shape_library as L  # noqa: E402

from clipswarm_gcs.formation.shapes import SHAPES  # noqa: E402

RING = ('<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 24 24"><path d="M12 2a10 10 0 1 0 0.01 0z '
        'M12 3.5a8.5 8.5 0 1 1 -0.01 0z"/></svg>')
FRAME = ('<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 10 10"><path d="M0 0H10V10H0Z M3 3V7H7V3Z"/></svg>')


def test_an_svg_path_with_a_hole_fills_around_it():
    mask = L.svg_mask(FRAME)
    share = mask.mean() / ((L.RES - 8) / L.RES) ** 2
    assert share == pytest.approx(1 - 0.16, abs=0.03)  # the 4 x 4 hole of a 10 x 10 square stays empty
    assert not mask[L.RES // 2, L.RES // 2] and mask[8, 8]


def test_the_drawable_rule_keeps_solid_icons_and_drops_line_art_and_scattered_parts():
    import material_design_icons_pack as mdi

    cat = L.judge_mask(L.svg_mask(mdi.get_icon("cat").svg))
    assert cat.drawable and cat.polygon is not None and len(cat.polygon) >= 12
    assert L.judge_mask(L.svg_mask(mdi.get_icon("bicycle").svg)).thick < L.THICK  # thin strokes
    assert L.judge_mask(L.svg_mask(mdi.get_icon("account").svg)).one_region < L.ONE_REGION  # head and body apart
    assert L.judge_mask(L.svg_mask(RING)).solid < L.SOLID  # an outline, not a region


def test_font_awesome_reads_with_its_search_terms():
    icons = {name: terms for name, _, terms in L.awesome_icons()}
    assert len(icons) > 1000 and "kitty" in icons["cat"]


def test_glyphs_are_letters_and_digits_with_no_everyday_word_for_a_name():
    glyphs = {name: phrases for name, _, phrases in L.glyphs()}
    assert len(glyphs) == 36 and "the letter K" in glyphs["letter K"] and "7" in glyphs["number 7"]
    assert not any(p.lower() in ("a", "i", "one") for ph in glyphs.values() for p in ph)
    assert L.judge_mask(L.glyph_mask("K")).drawable


def test_near_twins_merge_under_the_shorter_name_and_shared_terms_go():
    square = SHAPES["square"].polygon
    wobbly = square * np.array([1.02, 0.98])
    entries = [("square", square, ["square", "box"], "geometric"),
               ("square rounded", wobbly, ["square rounded", "tile", "blue"], "mdi"),
               ("star", SHAPES["star"].polygon, ["star", "tile"], "mdi"),
               ("heart", SHAPES["heart"].polygon, ["heart", "tile"], "mdi")]
    classes = L._merge(L._prune_terms(entries))
    assert sorted(c.name for c in classes) == ["heart", "square", "star"]
    sq = next(c for c in classes if c.name == "square")
    assert "square rounded" in sq.phrases and "box" in sq.phrases and sq.convex
    assert not any("tile" in c.phrases or "blue" in c.phrases for c in classes)  # 3 owners, and a colour
