"""The one search entry (`find_formations`) and the search-method registry: what `formation`, `plan` and
`fly` share, checked once for all three."""

from __future__ import annotations

import io
import json
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import typer
from rich.console import Console

from clipswarm_gcs import cli
from clipswarm_gcs.cli import app
from clipswarm_gcs.colour import NAMED, SHOW_WHITE
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.formation import find
from clipswarm_gcs.formation.layout import (formation_outline, largest_dark_stretch, on_outline_share, outline_layout,
                                            search_spacing)
from clipswarm_gcs.formation.methods import METHODS, SearchMethod, make_method
from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.polish import SHIFTS, LayoutChoice
from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.scorers.iou import IouScorer
from clipswarm_gcs.formation.search import search
from clipswarm_gcs.formation.shapes import PREDEFINED
from clipswarm_gcs.formation.start import initial_population, random_formations
from clipswarm_gcs.formation.types import Formation

QUIET = Console(file=io.StringIO())
SMALL = dict(robots=8, population=200, best=5, sampled=30, interior=4, random=30, method="paper")


def run_cli(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str]:
    monkeypatch.setattr(sys, "argv", ["clipswarm-gcs", *map(str, args)])
    with pytest.raises(SystemExit) as done:
        app()
    return done.value.code, capsys.readouterr().err


def test_more_robots_than_vehicles_is_refused_before_any_model_loads(monkeypatch):
    monkeypatch.setattr(find, "make_scorer", lambda *a: pytest.fail("the scorer was made"))
    with pytest.raises(UserError) as err:
        find.find_formations(["a square"], QUIET, clip="iou", vehicles=8, fleet_name="fleet.yaml", robots=9)
    assert str(err.value) == ("--robots 9 is more than the 8 vehicles of fleet.yaml; ask for at most 8 robots "
                              "or use a larger fleet")
    with pytest.raises(UserError, match="prompt is empty"):  # every prompt is checked before the first search
        find.find_formations(["a square", " "], QUIET, clip="iou")


def test_a_fleet_sets_the_robots_unless_fewer_are_asked_for():
    [all_of_them] = find.find_formations(["a square"], QUIET, clip="iou", vehicles=8, iterations=1,
                                         **{**SMALL, "robots": None})
    [fewer] = find.find_formations(["a square"], QUIET, clip="iou", vehicles=8, iterations=1, **{**SMALL, "robots": 6})
    assert (all_of_them.robots, fewer.robots) == (8, 6)


def test_formation_plan_and_fly_make_the_scorer_alike_and_record_it(monkeypatch, capsys, tmp_path):
    made = []

    def make_scorer(spec, precision, device):
        made.append((spec, precision, device))
        return IouScorer()

    monkeypatch.setattr(find, "make_scorer", make_scorer)
    search_args = ["--clip", "iou", "--precision", "fp32", "--device", "cpu", "--iterations", "1",
                   "--method", "paper", "--warm-start", "paper", "--layout", "found", "--drawing", "lights",
                   "--contour", "alpha"]
    runs = {
        "formation": (["formation", "a square", *search_args, "--robots", "8", "--out", tmp_path / "f"],
                      tmp_path / "f" / "formation.json"),
        "plan": (["plan", "a square", *search_args, "--out", tmp_path / "p"], tmp_path / "p" / "formation.json"),
        "fly": (["fly", "a square", *search_args, "--dry-run", "--missions", tmp_path / "m"], None),
    }
    params = {}
    for command, (args, path) in runs.items():
        code, err = run_cli(monkeypatch, capsys, *args)
        assert code == 0, err
        path = path or next((tmp_path / "m").glob("*/formation.json"))
        params[command] = json.loads(path.read_text())["params"]
    assert made == [("iou", "fp32", "cpu")] * 3
    for command, p in params.items():
        assert (p["method"], p["warm_start"], p["robots"]) == ("paper", "paper", 8), command
        assert (p["layout"], p["layout_kept"], p["drawing"]) == ("found", "found", "lights"), command
        assert p["contour"] == "alpha", command  # a square, drawn as asked, not as its shape would choose
        assert p["precision"] == "fp32" and p["device"] == "cpu", command  # what the scorer resolved (IoU: asked)


def test_each_prompt_gets_its_shapes_drawing_unless_one_is_given():
    assert [find.contour_for(p, IouScorer()) for p in ("a square", "a star", "a giraffe")] == ["hull", "alpha", "alpha"]

    class Suggests(IouScorer):
        def suggested_contour(self, prompt):
            return "alpha"

    assert find.contour_for("a square", Suggests()) == "alpha"  # the scorer's own choice wins
    found = find.find_formations(["a square", "a star"], QUIET, clip="iou", iterations=1, **SMALL)
    assert [f.params["contour"] for f in found] == ["hull", "alpha"]
    [given] = find.find_formations(["a star"], QUIET, clip="iou", iterations=1, contour="hull", **SMALL)
    assert given.params["contour"] == "hull"


def test_each_formation_found_gets_its_colour():
    found = find.find_formations(["a red square", "a star", "a hexagon"], QUIET, clip="iou", iterations=1, **SMALL)
    assert [f.colour for f in found] == [NAMED["red"], NAMED["yellow"], SHOW_WHITE]


@pytest.mark.parametrize("warm_start", ["none", "paper", "extended"])
def test_one_iteration_returns_the_best_of_the_first_population_with_or_without_a_warm_start(warm_start):
    """With no warm start the first population is uniform formations only, and the best is one of the
    seed's; with one, the best is one of the warm start's triangles, which beat every scatter."""
    params = SearchParams(warm_start=warm_start, iterations=1, **SMALL)
    [found] = find.find_formations(["a triangle"], QUIET, clip="iou", seed=3, iterations=1, warm_start=warm_start,
                                   layout="found", **SMALL)
    uniform = random_formations(np.random.default_rng(3), params.population, params.robots)
    first = initial_population(np.random.default_rng(3), params.population, params.robots, warm_start)
    (k,) = [k for k, f in enumerate(first) if np.array_equal(found.positions, f)]
    from_warm_start = not np.array_equal(first[k], uniform[k])
    assert from_warm_start == (warm_start != "none")
    if from_warm_start:
        assert PREDEFINED[k % len(PREDEFINED)] == "triangle"
    assert found.params["warm_start"] == warm_start


def test_race_is_the_default_method_and_both_are_search_methods():
    assert SearchParams().method == "race" and SearchParams().warm_start == "extended"
    [method] = [p for p in typer.main.get_command(cli.cli).commands["formation"].params if p.name == "method"]
    assert method.default == SearchParams().method  # the CLI's default is the search's
    for name in METHODS:
        assert isinstance(make_method(name), SearchMethod) and make_method(name).name == name
    assert make_method("race") is not make_method("race")  # a fresh one a search: a method may remember


def test_unknown_method_and_warm_start_are_one_line_naming_the_known_ones():
    with pytest.raises(UserError) as err:
        find.find_formations(["a square"], QUIET, clip="iou", method="nosuch")
    assert str(err.value) == "unknown search method 'nosuch'; use one of: paper, race"
    with pytest.raises(UserError, match="warm start must be one of paper, extended, none, got 'some'"):
        SearchParams(warm_start="some")


class Still:
    """A method that keeps its population: enough to show a new method plugs in by one name."""

    name = "still"

    def budget(self, params):
        return 3 * params.population

    def first_population(self, rng, params, known=()):
        return random_formations(rng, params.population, params.robots)

    def next_population(self, rng, params, population, scores, on_contour, drawer, slope):
        return population


def test_a_new_method_is_one_module_and_one_name(monkeypatch):
    monkeypatch.setitem(sys.modules, "still_method", SimpleNamespace(METHOD=Still))
    monkeypatch.setitem(METHODS, "still", "still_method")
    params = SearchParams(**{**SMALL, "method": "still"})
    found = search("a square", IouScorer(), params, seed=0)
    assert found.params["method"] == "still" and found.history[0] == found.history[-1] and len(found.history) == 3
    assert Formation.from_dict(found.to_dict()).params["method"] == "still"


def test_layout_found_is_the_search_formation_unchanged():
    params = SearchParams.scaled(iterations=2, contour="hull", **SMALL)
    [kept] = find.find_formations(["a square"], QUIET, clip="iou", seed=1, layout="found", iterations=2, **SMALL)
    searched = search("a square", IouScorer(), params, seed=1)
    np.testing.assert_array_equal(kept.positions, searched.positions)
    assert kept.score == searched.score and kept.history == searched.history
    assert (kept.params["layout"], kept.params["layout_kept"]) == ("found", "found")
    assert "layout_scores" not in kept.params


def test_layout_outline_rescores_both_in_one_batch_polishes_keeps_one_and_says_which(monkeypatch):
    class Counting(IouScorer):
        batches: list[int] = []

        def score(self, images):
            self.batches.append(len(images))
            return super().score(images)

    out = io.StringIO()
    scorer = Counting()
    params = SearchParams.scaled(iterations=3, **{**SMALL, "robots": 16})
    searched = search("a square", scorer, params, seed=2)
    searches = len(scorer.batches)
    scorer.batches.clear()
    monkeypatch.setattr(find, "make_scorer", lambda *a: scorer)
    [kept] = find.find_formations(["a square"], Console(file=out, width=300), clip="iou", seed=2, iterations=3,
                                  **{**SMALL, "robots": 16})
    # after the search's own batches: the found formation and the even one, each over the sub-pixel shifts,
    # then the polish's batches, as many drawings as the params record
    layout = scorer.batches[searches:]
    assert layout[0] == 2 * SHIFTS ** 2
    p = kept.params
    assert sum(layout[1:]) == p["layout_polish_evaluations"]
    assert p["layout"] == "outline" and p["layout_kept"] in ("outline", "found")
    scores = p["layout_scores"]
    assert set(scores) == {"found", "outline", "even"} and kept.score == scores[p["layout_kept"]]
    assert scores["outline"] >= scores["even"]  # the polish never lowers the score
    if p["layout_kept"] == "found":
        np.testing.assert_array_equal(kept.positions, searched.positions)
    else:
        own = formation_outline(kept.positions, "hull")
        assert on_outline_share(kept.positions, own) == 1.0 and largest_dark_stretch(kept.positions, own) <= 1.3
        if not p["layout_polish_evaluations"]:
            np.testing.assert_array_equal(kept.positions,
                                          outline_layout(searched.positions, "hull", search_spacing(searched)))
    [line] = [line for line in out.getvalue().splitlines() if line.startswith("layout:")]
    assert ("evenly on the outline are kept" in line) == (p["layout_kept"] == "outline"), line
    assert f"{p['layout_polish_evaluations']} evaluations" in line or "no polish" in line, line
    assert json.loads(json.dumps(kept.to_dict()))["params"]["layout_scores"] == scores


def test_an_unknown_layout_or_drawing_is_refused_before_any_model_loads(monkeypatch):
    monkeypatch.setattr(find, "make_scorer", lambda *a: pytest.fail("the scorer was made"))
    with pytest.raises(UserError) as err:
        find.find_formations(["a square"], QUIET, clip="iou", layout="lights")
    assert str(err.value) == "unknown layout 'lights'; use one of: outline, found"
    with pytest.raises(UserError, match="drawing must be one of contour, lights, got 'neon'"):
        find.find_formations(["a square"], QUIET, clip="iou", drawing="neon")


def test_the_search_shows_the_scorer_lights_drawings_when_asked():
    class Recording(IouScorer):
        seen: list[np.ndarray] = []

        def score(self, images):
            self.seen.append(images.copy())
            return super().score(images)

    params = SearchParams(drawing="lights", iterations=2, warm_start="paper", batch_size=50, **SMALL)
    found = search("a square", Recording(), params, seed=4)
    first = initial_population(np.random.default_rng(4), params.population, params.robots, "paper")[:50]
    np.testing.assert_array_equal(Recording.seen[0], Drawer(128, "hull", drawing="lights").draw(first).images)
    assert found.params["drawing"] == "lights" and len(found.history) == 2


def test_the_layout_line_says_what_was_kept_on_what_scores_after_how_many_evaluations():
    formation = Formation(positions=np.eye(3, 2), prompt="a square", score=0.3)
    polished = find.layout_line(LayoutChoice(formation, "outline", 0.30, 0.29, np.eye(3, 2), np.eye(3, 2), 0.25, 512))
    assert polished == ("layout: the robots evenly on the outline are kept: 0.2900 (polished from 0.2500 in 512 "
                        "evaluations) against the found formation's 0.3000 (within 0.02)")
    rejected = find.layout_line(LayoutChoice(formation, "found", 0.30, 0.20, np.eye(3, 2), np.eye(3, 2), 0.1, 1536))
    assert rejected == ("layout: the found formation is kept: the robots evenly on the outline score 0.2000 "
                        "(polished from 0.1000 in 1536 evaluations) against the found formation's 0.3000")
