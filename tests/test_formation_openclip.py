"""The open_clip scorer on a tiny real open_clip model with random weights (no download, builds in ~0.05 s)."""

from __future__ import annotations

import json
import sys

import numpy as np
import open_clip
import pytest
import torch
from PIL import Image
from safetensors.torch import save_file

from clipswarm_gcs.cli import app
from clipswarm_gcs.colour import BASIC, NAMED
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.formation.colour import choose_colour
from clipswarm_gcs.formation.evaluate import Evaluator
from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.scorers import Scorer, make_scorer
from clipswarm_gcs.formation.scorers.iou import IouScorer
from clipswarm_gcs.formation.scorers.openclip import ClipScorer, ImageNorm
from clipswarm_gcs.formation.search import search
from clipswarm_gcs.formation.types import Formation

TINY = "clipswarm-test-tiny"
TINY_CFG = {
    "embed_dim": 32,
    "vision_cfg": {"image_size": 64, "layers": 2, "width": 64, "patch_size": 16, "head_width": 32},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 2},
}
SMALL = SearchParams(method="paper", robots=12, iterations=2, population=64, best=4, sampled=16, interior=2, random=16,
                     batch_size=32)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[torch.nn.Module, object]:
    """A registered tiny open_clip config, its model (seeded random weights) and its eval preprocess."""
    cfg_dir = tmp_path_factory.mktemp("open_clip_cfg")
    (cfg_dir / f"{TINY}.json").write_text(json.dumps(TINY_CFG))
    open_clip.add_model_config(cfg_dir)
    torch.manual_seed(0)
    model, _, preprocess = open_clip.create_model_and_transforms(TINY, pretrained=None)
    return model, preprocess


def _scorer(model: torch.nn.Module, precision: str = "fp32") -> ClipScorer:
    return ClipScorer(model, open_clip.get_tokenizer(TINY), ImageNorm.from_model(model), device="cpu",
                      precision=precision, id=f"{TINY}:random")


def _drawings(size: int, n: int = 12, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return Drawer(size, "hull").draw(rng.uniform(0, 100, (n, 25, 2))).images.copy()


def test_fast_preprocessing_equals_open_clip_preprocess(tiny):
    model, preprocess = tiny
    scorer = _scorer(model)
    images = _drawings(scorer.image_size)
    reference = torch.stack([preprocess(Image.fromarray(im)) for im in images])
    fast = scorer.prepare(images)
    assert fast.shape == reference.shape == (len(images), 3, 64, 64)
    diff = (fast - reference).abs().max().item()
    print(f"max |fast - open_clip preprocess| = {diff:.2e}")
    assert diff <= 1e-5


def test_drawings_of_another_size_are_resized_like_preprocess(tiny):
    model, preprocess = tiny
    scorer = _scorer(model)
    images = _drawings(96)
    reference = torch.stack([preprocess(Image.fromarray(im)) for im in images])
    fast = scorer.prepare(images)
    assert fast.shape == reference.shape
    assert (fast - reference).abs().mean().item() < 0.01  # torch's bicubic is not PIL's, bit for bit


def test_rgb_images_are_prepared_like_open_clip_preprocess(tiny):
    model, preprocess = tiny
    images = np.random.default_rng(1).integers(0, 256, (3, 64, 64, 3), dtype=np.uint8)
    reference = torch.stack([preprocess(Image.fromarray(im)) for im in images])
    assert (_scorer(model).prepare(images) - reference).abs().max().item() <= 1e-5


def test_clip_chooses_among_the_ten_colours_by_their_plain_images(tiny):
    scorer = _scorer(tiny[0])
    shown = []
    encode_images = scorer.encode_images
    scorer.encode_images = lambda images: (shown.append(images.copy()), encode_images(images))[1]
    chosen = [choose_colour("the contour of a leaf", scorer) for _ in range(2)]
    assert chosen[0] == chosen[1] and chosen[0] in BASIC  # deterministic, one of the ten
    plain = shown[0]
    assert plain.shape == (10, 64, 64, 3) and (plain == plain[:, :1, :1]).all()  # uniformly filled, model size
    assert [tuple(p[0, 0]) for p in plain] == [c.rgb for c in BASIC]
    cosine = (encode_images(plain) @ scorer.encode_texts(["leaf"])[0]).numpy()  # CS(word, I_c)
    assert chosen[0] == BASIC[int(np.argmax(cosine))]
    assert choose_colour("a red heart", scorer) == NAMED["red"] and len(shown) == 2  # named: no model asked


def test_batched_scores_equal_one_by_one_scores(tiny):
    scorer = _scorer(tiny[0])
    scorer.set_prompt("a diamond")
    images = _drawings(scorer.image_size)
    batched = scorer.score(images)
    single = np.concatenate([scorer.score(images[i:i + 1]) for i in range(len(images))])
    assert batched.shape == (len(images),)
    np.testing.assert_allclose(batched, single, atol=1e-5)
    assert np.ptp(batched) > 0  # different drawings, different scores


def test_bf16_autocast_scores_close_to_fp32(tiny):
    images = _drawings(64)
    scores = {}
    for precision in ("fp32", "bf16"):
        scorer = _scorer(tiny[0], precision)
        scorer.set_prompt("a diamond")
        scores[precision] = scorer.score(images)
    np.testing.assert_allclose(scores["bf16"], scores["fp32"], atol=0.01)


def test_scorers_implement_the_protocol(tiny):
    assert isinstance(_scorer(tiny[0]), Scorer) and isinstance(IouScorer(), Scorer)


def test_auto_precision_resolves_to_fp32_or_bf16(tiny):
    assert _scorer(tiny[0], "fp32").precision == "fp32" and _scorer(tiny[0], "bf16").precision == "bf16"
    assert _scorer(tiny[0], "auto").precision in ("fp32", "bf16")


def test_scores_are_cosine_similarities_with_the_prompt(tiny):
    model = tiny[0]
    scorer = _scorer(model)
    scorer.set_prompt("a circle")
    images = _drawings(64, n=4)
    with torch.no_grad():
        img = model.encode_image(scorer.prepare(images))
        txt = model.encode_text(open_clip.get_tokenizer(TINY)(["a circle"]))
    expected = torch.nn.functional.cosine_similarity(img, txt).numpy()
    np.testing.assert_allclose(scorer.score(images), expected, atol=1e-5)


def test_search_embeds_the_text_once_and_is_deterministic(tiny):
    scorer = _scorer(tiny[0])
    calls = []
    encode_text = scorer.model.encode_text
    scorer.model.encode_text = lambda tokens: (calls.append(len(tokens)), encode_text(tokens))[1]
    runs = [search("a diamond", scorer, SMALL, seed=3) for _ in range(2)]
    assert calls == [1, 1]  # one prompt, once per run
    np.testing.assert_array_equal(runs[0].positions, runs[1].positions)
    assert runs[0].history == runs[1].history and len(runs[0].history) == SMALL.iterations
    assert runs[0].scorer == f"{TINY}:random"


def test_local_checkpoint_loads_through_make_scorer(tiny, tmp_path):
    model = tiny[0]
    images = _drawings(64)
    reference = _scorer(model)
    reference.set_prompt("a star")
    expected = reference.score(images)
    state = {k: v.contiguous() for k, v in model.state_dict().items()}
    save_file(state, tmp_path / "tiny.safetensors")
    torch.save(state, tmp_path / "tiny.pt")
    for name in ("tiny.safetensors", "tiny.pt"):
        scorer = make_scorer(f"{TINY}:{tmp_path / name}", precision="fp32", device="cpu")
        assert scorer.id == f"{TINY}:{tmp_path / name}" and scorer.image_size == 64
        scorer.set_prompt("a star")
        np.testing.assert_allclose(scorer.score(images), expected, atol=1e-6)


def test_checkpoint_of_another_model_is_a_user_error(tiny, tmp_path):
    torch.save({"not": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(UserError, match="does not load into open_clip model"):
        make_scorer(f"{TINY}:{tmp_path / 'other.pt'}", precision="fp32", device="cpu")


def test_formation_command_with_a_local_checkpoint(tiny, tmp_path, monkeypatch, capsys):
    weights = tmp_path / "tiny.safetensors"
    save_file({k: v.contiguous() for k, v in tiny[0].state_dict().items()}, weights)
    out = tmp_path / "run"
    monkeypatch.setattr(sys, "argv", [
        "clipswarm-gcs", "formation", "a diamond", "--clip", f"{TINY}:{weights}", "--precision", "fp32",
        "--robots", "12", "--method", "paper", "--iterations", "6", "--population", "64", "--best", "4", "--sampled", "16",
        "--interior", "2", "--random", "16", "--seed", "5", "--out", str(out)])
    with pytest.raises(SystemExit) as done:
        app()
    assert done.value.code == 0, capsys.readouterr().err
    result = Formation.load(out / "formation.json")
    assert result.prompt == "a diamond" and result.seed == 5 and result.scorer == f"{TINY}:{weights}"
    assert result.positions.shape == (12, 2) and len(result.history) == 6
    assert result.params["population"] == 64 and result.params["precision"] == "fp32"
    scores = result.params["layout_scores"]  # --layout outline, the default: the kept one's score, both recorded
    assert result.score == scores[result.params["layout_kept"]]
    # rescored steady (polish.steady_score: the mean over sub-pixel shifts), near the search's own best
    assert abs(scores["found"] - max(result.history)) < 0.05
    assert sorted(p.name for p in out.glob("*.png")) == ["best_0001.png", "best_0006.png", "similarity.png"]


@pytest.mark.parametrize("contour", ["hull", "alpha"])
def test_scoring_in_lanes_gives_each_formation_the_score_it_gets_alone(tiny, contour):
    model, _ = tiny
    scorer = _scorer(model)
    scorer.set_prompt("a diamond")
    population = np.random.default_rng(4).uniform(0, 100, (70, 25, 2))  # batches of 32, 32 and 6
    drawn = Drawer(scorer.image_size, contour).draw(population)
    alone = np.concatenate([scorer.score(image[None]) for image in drawn.images])
    threads, ours = [], torch.get_num_threads()

    def start() -> None:
        ClipScorer.lane_start()
        threads.append(torch.get_num_threads())

    scorer.lane_start = start  # type: ignore[method-assign]
    for lanes in (1, 2, 3):
        with Evaluator(scorer, contour, batch_size=32, lanes=lanes) as evaluate:
            evaluated = evaluate(population)
        np.testing.assert_allclose(evaluated.scores, alone, atol=1e-5)
        np.testing.assert_array_equal(evaluated.on_contour, drawn.on_contour)
    assert threads == [1] * 5  # the lanes (2 and 3 of them) run torch on one thread each
    assert torch.get_num_threads() == ours  # and this thread's torch keeps its own
