"""`clipswarm-gcs plan`: writes the plan files, and turns every bad input into one line and exit code 2."""

import json
import sys

import numpy as np
import pytest
import yaml

from clipswarm_gcs.cli import app
from clipswarm_gcs.formation.types import Formation

from plan_cases import diamond


def run(monkeypatch, capsys, *args) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["clipswarm-gcs", *map(str, args)])
    with pytest.raises(SystemExit) as exit_info:
        app()
    out, err = capsys.readouterr()
    return exit_info.value.code, out, err


def write_fleet(path, count=8, **sections):
    data = {"sitl": {"kind": "fake", "count": count}, **sections}
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture
def shape(tmp_path):
    return diamond(8).save(tmp_path / "runs" / "diamond" / "formation.json")


def test_plan_from_a_formation_file_writes_json_zip_png(monkeypatch, capsys, tmp_path, shape):
    out = tmp_path / "plans" / "diamond"
    code, stdout, err = run(monkeypatch, capsys, "plan", "--formation", shape,
                            "--fleet", write_fleet(tmp_path / "fleet.yaml"), "--out", out)
    assert code == 0, err
    assert {p.name for p in out.iterdir()} == {"plan.json", "skybrush.zip", "plan.png"}
    assert "separation" in stdout and "ok" in stdout
    plan = json.loads((out / "plan.json").read_text())
    assert plan["safety"]["ok"] and len(plan["vehicles"]) == 8


def test_plan_without_fleet_uses_the_demo_fleet(monkeypatch, capsys, tmp_path, shape):
    code, _, err = run(monkeypatch, capsys, "plan", "--formation", shape, "--formation", shape,
                       "--assignment", "bottleneck", "--out", tmp_path / "out")
    assert code == 0, err
    plan = json.loads((tmp_path / "out" / "plan.json").read_text())
    assert [v["url"] for v in plan["vehicles"]][:2] == ["udpin://127.0.0.1:14540", "udpin://127.0.0.1:14541"]
    assert plan["options"]["assignment"] == "bottleneck"
    assert [p["name"] for p in plan["phases"]].count("hold") == 2


def bad_inputs(tmp_path, shape):
    """(name, extra args, expected message part) for every kind of mistake a user makes here."""
    fleet = write_fleet(tmp_path / "ok.yaml")
    small = write_fleet(tmp_path / "small.yaml", count=5)
    zero = write_fleet(tmp_path / "zero.yaml", limits={"max_speed_xy": 0})
    negative = write_fleet(tmp_path / "neg.yaml", limits={"max_acceleration": -1.0})
    fence = write_fleet(tmp_path / "fence.yaml", limits={"geofence": [[-8, -8], [8, -8], [8, 8], [-8, 8]]})
    homes_out = write_fleet(tmp_path / "homes-out.yaml", limits={"geofence": [[20, 20], [40, 20], [40, 40]]})
    tiny = write_fleet(tmp_path / "tiny.yaml", show={"size": 6})
    twin = Formation(positions=np.array([[10, 10], [10, 10], [80, 80]], float), prompt="twins", score=0)
    twin_path = twin.save(tmp_path / "twin.json")
    broken = tmp_path / "broken.yaml"
    broken.write_text("vehicles: [\n")
    return [
        ("fleet smaller than formation", ["--formation", shape, "--fleet", small],
         "fleet has 5 vehicles but the formation needs 8"),
        ("points too close at this size", ["--formation", shape, "--fleet", tiny], "set show.size to at least"),
        ("coincident points", ["--formation", twin_path, "--fleet", fleet], "coincide"),
        ("zero limit", ["--formation", shape, "--fleet", zero], "limits.max_speed_xy: Input should be greater than 0"),
        ("negative limit", ["--formation", shape, "--fleet", negative], "limits.max_acceleration"),
        ("geofence excludes formation", ["--formation", shape, "--fleet", fence], "outside limits.geofence"),
        ("homes outside geofence", ["--formation", shape, "--fleet", homes_out], "is outside limits.geofence"),
        ("missing fleet file", ["--formation", shape, "--fleet", tmp_path / "none.yaml"], "does not exist"),
        ("broken YAML", ["--formation", shape, "--fleet", broken], "not valid YAML"),
        ("missing formation", ["--formation", tmp_path / "none.json", "--fleet", fleet], "does not exist"),
        ("unknown assignment", ["--formation", shape, "--fleet", fleet, "--assignment", "greedy"],
         "unknown assignment"),
        ("neither prompt nor formation", ["--fleet", fleet], "give either prompts or --formation"),
    ]


def test_bad_inputs_are_one_line_and_exit_code_2(monkeypatch, capsys, tmp_path, shape):
    for name, args, message in bad_inputs(tmp_path, shape):
        out = tmp_path / "out" / name.replace(" ", "-")
        code, _, err = run(monkeypatch, capsys, "plan", *args, "--out", out)
        assert code == 2, (name, err)
        assert err.startswith("error: ") and message in err and err.count("\n") == 1, (name, err)
        assert "Traceback" not in err
        assert not out.exists(), f"{name}: nothing may be written"
    # the file and the field are named
    _, _, err = run(monkeypatch, capsys, "plan", "--formation", shape, "--fleet", tmp_path / "zero.yaml")
    assert str(tmp_path / "zero.yaml") in err


def test_plan_from_a_prompt_searches_first(monkeypatch, capsys, tmp_path):
    """The prompt path, with the IoU test scorer and one search iteration to stay fast."""
    out = tmp_path / "prompt"
    code, _, err = run(monkeypatch, capsys, "plan", "a diamond", "--clip", "iou", "--budget", "60", "--out", out)
    assert code == 0, err
    shape = Formation.load(out / "formation.json")  # one formation: named as `formation` and `fly` name it
    assert shape.prompt == "a diamond" and shape.robots == 8  # as many robots as the fleet has vehicles
    plan = json.loads((out / "plan.json").read_text())
    assert plan["formations"][0]["prompt"] == "a diamond"
