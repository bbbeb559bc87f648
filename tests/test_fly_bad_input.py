"""Bad input stops `fly` with one clear line and exit code 2, before anything is armed."""

from __future__ import annotations

import yaml
from fly_support import diamond_file, run_cli, write_fleet

from clipswarm_gcs.frames import GeoPoint
from clipswarm_gcs.mission.record import MissionRecord
from clipswarm_gcs.sitl.fake.fleet import FakeFleet, VehicleSpec


def _edit(path, change):
    data = yaml.safe_load(path.read_text())
    change(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _one_error_line(result):
    lines = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    return lines[0]


def test_duplicate_sysid(tmp_path):
    fleet = _edit(write_fleet(tmp_path / "fleet.yaml", 3), lambda d: d["vehicles"][2].update(sysid=1))
    result = run_cli("fly", "a diamond", "--fleet", str(fleet), "--formation",
                     str(diamond_file(tmp_path / "f.json", 3)), "--missions", str(tmp_path / "m"))
    assert result.returncode == 2
    line = _one_error_line(result)
    assert "sysid 1" in line and "drone-1" in line and "drone-3" in line
    assert not (tmp_path / "m").exists()


def test_duplicate_port_in_two_urls(tmp_path):
    def same_port(d):
        port = d["vehicles"][0]["url"].rsplit(":", 1)[1]
        d["vehicles"][1]["url"] = f"udpout://127.0.0.1:{port}"

    fleet = _edit(write_fleet(tmp_path / "fleet.yaml", 3), same_port)
    result = run_cli("fly", "a diamond", "--fleet", str(fleet), "--formation",
                     str(diamond_file(tmp_path / "f.json", 3)), "--missions", str(tmp_path / "m"))
    assert result.returncode == 2
    line = _one_error_line(result)
    assert "port" in line and "two different URLs" in line and "drone-2" in line


def test_unreachable_vehicle_is_named_and_nothing_arms(tmp_path):
    fleet = write_fleet(tmp_path / "fleet.yaml", 3, sitl=False)
    data = yaml.safe_load(fleet.read_text())
    ports = [int(v["url"].rsplit(":", 1)[1]) for v in data["vehicles"]]
    origin = GeoPoint(47.397742, 8.545594, 488.0)
    specs = [VehicleSpec(sysid=v["sysid"], gcs_port=p, home_offset_m=(v["home"]["north"], v["home"]["east"]))
             for v, p in zip(data["vehicles"][:2], ports[:2])]  # drone-3 never comes up
    missions = tmp_path / "m"
    with FakeFleet(specs, origin=origin) as fake:
        result = run_cli("fly", "a diamond", "--fleet", str(fleet), "--formation",
                         str(diamond_file(tmp_path / "f.json", 3)), "--missions", str(missions),
                         "--connect-timeout", "3", "--no-live")
        armed = [fake.vehicle(s.sysid).commander.armed for s in specs]
    assert result.returncode == 2
    line = _one_error_line(result)
    assert "1 of 3 vehicles not heard from" in line and "drone-3 (sysid 3" in line and str(ports[2]) in line
    assert "drone-1" not in line
    assert armed == [False, False]
    (record,) = missions.glob("*/record.jsonl")
    rec = MissionRecord.load(record)
    assert rec.end["outcome"] == "refused" and rec.events_of("connect_failed")[0]["detail"]["missing"] == [3]
    assert not rec.events_of("command")


def test_prompt_the_scorer_rejects(tmp_path):
    fleet = write_fleet(tmp_path / "fleet.yaml", 3)
    for prompt, clip in (("   ", []), ("a banana", ["--clip", "iou"])):
        result = run_cli("fly", prompt, "--fleet", str(fleet), *clip, "--budget", "1", "--missions",
                         str(tmp_path / "m"))
        assert result.returncode == 2, result.stderr
        line = _one_error_line(result)
        assert "prompt" in line or "shape" in line
    assert not (tmp_path / "m").exists()  # nothing started, nothing recorded


def test_unknown_policy_and_fault_keys(tmp_path):
    fleet = write_fleet(tmp_path / "fleet.yaml", 3, faults={7: {"refuse_arming": True}})
    args = ["--formation", str(diamond_file(tmp_path / "f.json", 3)), "--missions", str(tmp_path / "m")]
    result = run_cli("fly", "a diamond", "--fleet", str(fleet), *args)
    assert result.returncode == 2 and "sitl.faults names 7" in _one_error_line(result)
    result = run_cli("fly", "a diamond", "--fleet", str(fleet), "--policy", "panic", *args)
    assert result.returncode == 2 and "unknown --policy 'panic'" in _one_error_line(result)


def test_a_folder_where_a_file_belongs(tmp_path):
    """--fleet (fly, plan) and --formation naming a folder: one line saying so, exit 2."""
    formation, missions = str(diamond_file(tmp_path / "f.json", 3)), str(tmp_path / "m")
    fleet = str(write_fleet(tmp_path / "fleet.yaml", 3))
    folder = tmp_path / "fleets"
    folder.mkdir()
    for what, args in (("fleet file", ["fly", "a diamond", "--fleet", str(folder), "--formation", formation,
                                       "--missions", missions]),
                       ("fleet file", ["plan", "--formation", formation, "--fleet", str(folder),
                                       "--out", str(tmp_path / "p")]),
                       ("formation file", ["fly", "a diamond", "--fleet", fleet, "--formation", str(folder),
                                           "--missions", missions])):
        result = run_cli(*args)
        assert result.returncode == 2, result.stderr
        assert f"{what} {folder} is a folder" in _one_error_line(result)
    assert not (tmp_path / "m").exists() and not (tmp_path / "p").exists()


def test_replay_of_an_unreadable_record(tmp_path):
    """A record.jsonl.gz that is no gzip, or a record that is no JSON lines: one line naming the file, exit 2."""
    for name, data, message in (("record.jsonl.gz", b'{"k": "header"}\n', "cannot be read as gzip"),
                                ("record.jsonl", b"hello\nworld\n", "is not a clipswarm-gcs mission record"),
                                ("record.jsonl", b"[1, 2]\n[3]\n", "is not a clipswarm-gcs mission record")):
        folder = tmp_path / f"run-{len(list(tmp_path.iterdir()))}"
        folder.mkdir()
        (folder / name).write_bytes(data)
        result = run_cli("replay", str(folder))
        assert result.returncode == 2, result.stderr
        line = _one_error_line(result)
        assert message in line and str(folder / name) in line
        assert not (folder / "replay").exists()
