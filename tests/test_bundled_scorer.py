"""The shipped shape CLIP loads offline through the same scorer interface as open_clip models."""

from __future__ import annotations

import logging
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.scorers import PRECISIONS, Scorer, openclip
from clipswarm_gcs.formation.scorers.bundled import (CONFIG_PATH, RIVALS, SCORER_ID, UNK, WARM_SHAPES, WEIGHTS_PATH,
                                                     build_model, load_bundled, read_config, read_outlines,
                                                     scorer_from)
from clipswarm_gcs.formation.scorers.openclip import ClipScorer
from clipswarm_gcs.formation.shapes import SHAPES, normalize_polygon


@pytest.fixture(scope="module")
def scorer():
    return load_bundled("fp32", "cpu")


def test_checkpoint_ships_small_inside_the_package():
    assert WEIGHTS_PATH.is_file() and CONFIG_PATH.is_file()
    assert WEIGHTS_PATH.stat().st_size <= 20 * 2**20


OFFLINE_LOAD = """
import socket

def refuse(*args, **kwargs):
    raise OSError("the bundled model opened a network connection")

socket.socket.connect = socket.socket.connect_ex = socket.create_connection = refuse
from clipswarm_gcs.formation.scorers import make_scorer

scorer = make_scorer(None, "fp32", "cpu")  # what the search uses when --clip is not given
scorer.set_prompt("a square")
print(scorer.id, type(scorer.model).__module__, type(scorer.model).__name__)
"""


def test_loads_offline_in_a_fresh_process(tmp_path):
    """Offline from the start: the hub client reads HF_HUB_OFFLINE when it is imported, so the variable
    is set (and an empty cache given, and every socket connect refused) before anything is imported."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_HOME": str(tmp_path / "hf"), "XDG_CACHE_HOME": str(tmp_path)}
    done = subprocess.run([sys.executable, "-c", OFFLINE_LOAD], capture_output=True, text=True, env=env,
                          timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [SCORER_ID, "open_clip.model", "CLIP"]


def test_is_an_open_clip_model_behind_the_scorer_protocol(scorer):
    import open_clip

    assert isinstance(scorer, Scorer) and isinstance(scorer, ClipScorer)
    assert isinstance(scorer.model, open_clip.model.CLIP)
    assert scorer.id == SCORER_ID and scorer.image_size == 96
    images = Drawer(scorer.image_size).draw(np.random.default_rng(0).uniform(0, 100, (3, 20, 2))).images
    scorer.set_prompt("a square")
    scores = scorer.score(images)
    assert scores.shape == (3,) and np.isfinite(scores).all()


def test_training_preprocessing_is_the_scorers(scorer):
    import importlib.util
    import sys
    from pathlib import Path

    scripts = Path(__file__).parents[1] / "scripts"
    sys.path.insert(0, str(scripts))  # the trainer's own modules (shape_library, vocabulary_data) sit beside it
    spec = importlib.util.spec_from_file_location("train_shape_clip", scripts / "train_shape_clip.py")
    train = importlib.util.module_from_spec(spec)
    sys.modules["train_shape_clip"] = train
    spec.loader.exec_module(train)
    images = Drawer(96, "alpha").draw(np.random.default_rng(1).uniform(0, 100, (2, 30, 2))).images.copy()
    torch.testing.assert_close(train.to_input(torch.from_numpy(images)), scorer.prepare(images), atol=1e-5, rtol=0)


def test_the_vocabulary_holds_the_geometric_shapes_and_thousands_of_names(scorer):
    v = scorer.vocabulary
    assert set(SHAPES) <= set(v.names) and len(v) >= 1000
    assert sum(len(p) for p in v.phrases) >= 3000
    assert v.convex[v.names.index("square")] and not v.convex[v.names.index("star")]


def test_prompt_vocabulary_check(scorer):
    v = scorer.vocabulary
    assert v.named_in("the contour of a drop") == "drop"
    assert v.named_in("an upside-down triangle") == "inverted triangle"  # the longer phrase wins
    assert v.named_in("a five-pointed star please") == "star"
    assert v.named_in("draw one star") == "star"  # "one" is no shape
    assert v.named_in("a kitty") == v.named_in("a cat") == "cat"  # an alias reaches its shape
    assert v.named_in("two cats") == "cat" and v.named_in("three butterflies") == v.named_in("a butterfly")  # plurals
    assert v.named_in("a bus") == "bus" and v.named_in("the boxes") == v.named_in("a box")
    tok = scorer.tokenizer
    assert tok.encode("two cats") == tok.encode("two cat") and tok.encode("cats")[1] != tok.stoi[UNK]
    assert v.named_in("the letter K") == "letter K" and v.named_in("the number 7") == "number 7"
    longest = max(v.names, key=lambda n: len(n.split()))
    assert len(longest.split()) > 6 and v.named_in(f"a {longest}") == longest  # however many words a name has
    assert scorer.knows("A Diamond") and not scorer.knows("a zyzzyva")
    assert scorer.out_of_vocabulary_note("a diamond") is None
    note = scorer.out_of_vocabulary_note("a zyzzyva")
    assert "\n" not in note and "--clip" in note and "nearest it knows:" in note


def test_rivals_keep_the_prompts_wording_and_are_the_nearest_few(scorer):
    rivals = scorer.rival_captions("the contour of a drop")
    assert len(rivals) == RIVALS + 2 < len(scorer.vocabulary)
    assert "the contour of a random scatter" in rivals and "the contour of a irregular blob" in rivals
    assert all(r.startswith("the contour of a ") for r in rivals) and "the contour of a drop" not in rivals
    assert len(scorer.rival_captions("a zyzzyva")) == RIVALS + 2


def test_the_drawing_follows_the_prompts_shape(scorer):
    assert scorer.suggested_contour("a square") == "hull"
    assert [scorer.suggested_contour(p) for p in ("a star", "a cat", "the letter K", "a zyzzyva")] == ["alpha"] * 4


def test_each_shape_ships_its_outline_and_the_nearest_seed_the_search(scorer):
    v = scorer.vocabulary
    assert len(v.outlines) == len(v) and all(o.ndim == 2 and len(o) >= 3 for o in v.outlines)
    for outline in v.outlines[::50]:  # as `shapes.Shape` has them: CCW, area 1, centroid 0
        np.testing.assert_allclose(normalize_polygon(outline), outline, atol=1e-4)
    np.testing.assert_allclose(v.outlines[v.names.index("square")], SHAPES["square"].polygon, atol=1e-6)
    cat = scorer.known_shapes("a kitty")
    assert cat[0].name == "cat" and len(cat) == WARM_SHAPES and len({k.name for k in cat}) == WARM_SHAPES
    assert cat[0].polygon is v.outlines[v.names.index("cat")]
    assert "zyzzyva" not in {k.name for k in scorer.known_shapes("a zyzzyva")}  # nearest by the text tower


def test_the_folded_tower_scores_as_the_model_as_trained(scorer):
    plain = build_model(read_config()["model_cfg"])
    plain.load_state_dict(load_file(str(WEIGHTS_PATH)))
    images = Drawer(scorer.image_size).draw(np.random.default_rng(5).uniform(0, 100, (8, 30, 2))).images
    with torch.inference_mode():
        x = scorer.prepare(images).contiguous()
        want = torch.nn.functional.normalize(plain.eval().encode_image(x), dim=-1)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in scorer.model.visual.modules())
    torch.testing.assert_close(scorer.encode_images(images), want, atol=1e-4, rtol=0)


def test_unknown_prompt_still_scores_and_says_so_once(scorer, caplog):
    images = Drawer(scorer.image_size).draw(np.random.default_rng(2).uniform(0, 100, (2, 20, 2))).images
    with caplog.at_level(logging.WARNING):
        scorer.set_prompt("a zyzzyva")
        scorer.set_prompt("a zyzzyva")  # the polish and the colour set the search's prompt again
    assert len(caplog.records) == 1 and "--clip" in caplog.records[0].getMessage()
    with caplog.at_level(logging.WARNING):
        scorer.set_prompt("a quokka")
    assert len(caplog.records) == 2 and "'a quokka'" in caplog.records[1].getMessage()
    assert np.isfinite(scorer.score(images)).all()


@pytest.mark.parametrize("native", [True, False])
def test_precision_follows_the_one_bf16_rule_and_an_explicit_bf16_is_honoured(scorer, monkeypatch, caplog, native):
    """The bundled scorer and open_clip's resolve precision by `openclip.native_bf16` alone."""
    monkeypatch.setattr(openclip, "native_bf16", lambda device: native)
    with caplog.at_level(logging.WARNING):
        made = {p: scorer_from(scorer.model, read_config(), read_outlines(), p, "cpu").precision for p in PRECISIONS}
    assert made == {"auto": "bf16" if native else "fp32", "fp32": "fp32", "bf16": "bf16"}
    emulated = [r.getMessage() for r in caplog.records if "emulated" in r.getMessage()]
    assert len(emulated) == (0 if native else 1) and all("\n" not in m for m in emulated)


def test_each_config_read_is_its_own():
    read_config()["vocab"].append("zyzzyva")
    assert "zyzzyva" not in read_config()["vocab"]
