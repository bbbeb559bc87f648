"""`clipswarm-gcs formation`: what a run writes, and bad input as one line with exit code 2."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from clipswarm_gcs.cli import app
from clipswarm_gcs.formation.types import Formation

SMALL = ["--robots", "16", "--method", "paper", "--population", "200", "--best", "5", "--sampled", "30",
         "--interior", "4", "--random", "30"]


def run_cli(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["clipswarm-gcs", *args])
    with pytest.raises(SystemExit) as done:
        app()
    out, err = capsys.readouterr()
    return done.value.code, out, err


def test_formation_writes_json_and_the_papers_figures(tmp_path, monkeypatch, capsys):
    out = tmp_path / "diamond"
    code, stdout, _ = run_cli(monkeypatch, capsys, "formation", "a diamond", "--clip", "iou", "--iterations", "16",
                              "--seed", "0", "--out", str(out), *SMALL)
    assert code == 0
    result = Formation.load(out / "formation.json")
    assert result.prompt == "a diamond" and result.scorer == "iou:diamond" and result.seed == 0
    assert result.positions.shape == (16, 2) and result.contour == "hull"
    assert ((0 <= result.positions) & (result.positions <= 100)).all()
    assert len(result.history) == 16
    scores, kept = result.params["layout_scores"], result.params["layout_kept"]  # --layout outline, the default
    assert result.params["layout"] == "outline" and result.score == scores[kept]
    # rescored steady (polish.steady_score: the mean over sub-pixel shifts), near the search's own best
    assert abs(scores["found"] - max(result.history)) < 0.05
    assert result.params["population"] == 200 and result.params["lim"] == 2.0 and result.params["iterations"] == 16
    names = sorted(p.name for p in out.glob("*.png"))
    assert names == ["best_0001.png", "best_0006.png", "best_0015.png", "best_0016.png", "similarity.png"]
    for name in names:
        with Image.open(out / name) as im:
            assert min(im.size) > 200
    assert str(out / "formation.json") in stdout


@pytest.mark.parametrize("args, message", [
    (["", "--clip", "iou"], "the prompt is empty"),
    (["a diamond", "--robots", "2"], "robots must be at least 3"),
    (["a diamond", "--clip", "NoSuchModel-B-32:openai"], "unknown open_clip model 'NoSuchModel-B-32'"),
    (["a diamond", "--clip", "ViT-B-32:/no/such/weights.safetensors"], "checkpoint file /no/such/weights.safetensors does not exist"),
    (["a diamond", "--clip", "ViT-B-32:no_such_tag"], "has no pretrained tag 'no_such_tag'"),
    (["a diamond", "--clip", "ViT-B-32"], "is not NAME:TAG or NAME:/path/to/weights"),
    (["a diamond", "--precision", "fp16"], "unknown precision 'fp16'"),
    (["a diamond", "--contour", "star"], "contour must be one of hull, alpha"),
    (["a diamond", "--population", "700", "--best", "40", "--sampled", "250", "--random", "230"],
     "use a population of at least 760"),
    (["a blorp", "--clip", "iou"], "names none"),
    (["a diamond", "--method", "race", "--iterations", "5", "--lim", "1"],
     "--iterations, --lim are settings of --method paper, not of --method race; drop them, set the evaluations "
     "with --budget, or add --method paper"),
    (["a diamond", "--budget", "0"], "budget must be at least 1 evaluation"),
])
def test_bad_input_is_one_line_and_exit_code_2(args, message, tmp_path, monkeypatch, capsys):
    code, _, err = run_cli(monkeypatch, capsys, "formation", *args, "--out", str(tmp_path / "run"))
    assert code == 2
    assert message in err
    assert err.count("\n") == 1 and err.startswith("error: ") and "Traceback" not in err
    assert not (tmp_path / "run").exists()  # nothing written


def test_unreachable_model_hub_is_one_line_naming_the_local_file_option(tmp_path):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_HOME": str(tmp_path / "hf"), "XDG_CACHE_HOME": str(tmp_path)}
    done = subprocess.run(
        [sys.executable, "-c", "from clipswarm_gcs.cli import app; app()", "formation", "a diamond",
         "--clip", "ViT-B-32:openai", "--out", str(tmp_path / "run")],
        capture_output=True, text=True, env=env, timeout=120, cwd=Path(__file__).parent)
    assert done.returncode == 2, done.stderr
    err = done.stderr.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    assert "cannot download pretrained weights 'ViT-B-32:openai'" in err
    assert "--clip ViT-B-32:/path/to/open_clip_pytorch_model.bin" in err
