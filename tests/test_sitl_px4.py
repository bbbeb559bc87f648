"""PX4 SITL SIH instances started from a build folder (`sitl px4`, `fly` with `sitl: {kind: px4}`).

No PX4 is built here: a stand-in `bin/px4` (a small Python script) records its argv, PX4_*
environment and working directory, writes to stdout and stderr, and sleeps until signalled.
Nothing binds a port; every test stops what it started and checks that no process is left.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from fly_support import ORIGIN, cli, diamond_file, run_cli
from rich.console import Console

from clipswarm_gcs import px4
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet.manager import FlightOptions
from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs import pipeline
from clipswarm_gcs.pipeline import load_fleet
from clipswarm_gcs.sitl.px4_fleet import BUILD_ENV, Px4Fleet, find_build, px4_fleet, px4_instances

STANDIN = f"""#!{sys.executable}
import json, os, signal, sys, time
if os.environ.get("STANDIN_IGNORE_SIGINT"):
    signal.signal(signal.SIGINT, signal.SIG_IGN)
else:
    signal.signal(signal.SIGINT, lambda sig, frame: (open("stopped", "w").write(str(sig)), sys.exit(0)))
print("stand-in px4 out", flush=True)
print("stand-in px4 err", file=sys.stderr, flush=True)
if os.environ.get("STANDIN_EXIT"):
    sys.exit(int(os.environ["STANDIN_EXIT"]))
record = {{"argv": sys.argv, "cwd": os.getcwd(), "pid": os.getpid(),
          "env": {{k: v for k, v in os.environ.items() if k.startswith("PX4_")}}}}
with open("standin.tmp", "w") as f:
    json.dump(record, f)
os.replace("standin.tmp", "standin.json")
while True:
    time.sleep(60)
"""


@pytest.fixture
def build(tmp_path: Path) -> Path:
    """A PX4 build folder whose bin/px4 is the stand-in."""
    folder = tmp_path / "PX4-Autopilot" / "build" / "px4_sitl_default"
    (folder / "bin").mkdir(parents=True)
    (folder / "etc").mkdir()
    exe = folder / "bin" / "px4"
    exe.write_text(STANDIN)
    exe.chmod(0o755)
    return folder.resolve()


@pytest.fixture
def started(tmp_path: Path):
    """PIDs of stand-ins found under tmp_path; any still alive at the end are killed (ours only)."""
    yield lambda: [json.loads(p.read_text())["pid"] for p in sorted(tmp_path.rglob("standin.json"))]
    for record in tmp_path.rglob("standin.json"):
        pid = json.loads(record.read_text())["pid"]
        if _alive(pid):
            os.kill(pid, signal.SIGKILL)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _fleet_data(count: int, **sections) -> dict:
    """A fleet laid out as PX4 numbers its SITL instances, homes 5 m apart east of the origin."""
    vehicles = [{"name": f"px4-{i}", "url": f"udpin://127.0.0.1:{px4.sitl_api_port(i)}",
                 "sysid": px4.sitl_system_id(i), "home": {"east": 5.0 * i, "north": 0.0}} for i in range(count)]
    return {"version": 1, "vehicles": vehicles, "show": {"origin": ORIGIN}, **sections}


def _write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _records(workdir: Path, count: int, timeout: float = 60.0) -> list[dict]:
    """The stand-ins' records, instance by instance, once all `count` have written theirs."""
    paths = [workdir / f"instance_{i}" / "standin.json" for i in range(count)]
    deadline = time.monotonic() + timeout
    while not all(p.exists() for p in paths):
        assert time.monotonic() < deadline, f"stand-ins did not start: {[str(p) for p in paths if not p.exists()]}"
        time.sleep(0.05)
    return [json.loads(p.read_text()) for p in paths]


def _one_error_line(result: subprocess.CompletedProcess[str]) -> str:
    lines = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    return lines[0]


def test_instances_take_px4s_sysids_and_ports():
    config = FleetConfig.from_dict(_fleet_data(12))
    instances = px4_instances(config)
    assert [i.sysid for i in instances] == list(range(1, 13))
    assert [i.port for i in instances] == [*range(14540, 14550), 14549, 14549]  # >= 10 share 14549
    assert [i.home for i in instances] == [tuple(h) for h in config.homes_geodetic().tolist()]


@pytest.mark.parametrize("change, message", [
    (lambda v: v[1].update(sysid=7), "px4-1 (vehicle 2 of the fleet file) is PX4 SITL instance 1, which has sysid 2 "
                                     "and sends to UDP 14541: set its sysid: 2"),
    (lambda v: v[2].update(url="udpin://127.0.0.1:15000"), "set its url: udpin://127.0.0.1:14542"),
    (lambda v: v[0].update(url="udpout://127.0.0.1:14540"), "set its url: udpin://127.0.0.1:14540"),
    (lambda v: (v[0].update(sysid=2), v[1].update(sysid=1)), "set its sysid: 1"),
])
def test_a_vehicle_unlike_its_instance_says_what_to_change(change, message):
    data = _fleet_data(3)
    change(data["vehicles"])
    with pytest.raises(UserError) as err:
        px4_instances(FleetConfig.from_dict(data))
    assert message in str(err.value)


def test_build_folder_checks_say_how_to_build(build, tmp_path, monkeypatch):
    monkeypatch.delenv(BUILD_ENV, raising=False)
    for folder, message in ((None, f"give --build or set {BUILD_ENV}"), (tmp_path / "nowhere", "does not exist"),
                            (tmp_path, "has no executable bin/px4")):
        with pytest.raises(UserError, match=message) as err:
            find_build(folder, "--build")
        assert "make px4_sitl_default" in str(err.value)
    monkeypatch.setenv(BUILD_ENV, str(build))
    assert find_build(None, "--build") == build


def test_instances_start_at_their_homes_log_and_stop(build, tmp_path, started):
    config = FleetConfig.from_dict(_fleet_data(3, sitl={"kind": "px4", "build": str(build),
                                                         "params": {"COM_DISARM_LAND": 1}}))
    fleet = px4_fleet(config)
    workdir = tmp_path / "work"
    with fleet.running(workdir):
        records = _records(workdir, 3)
        pids = fleet.pids
    assert [r["pid"] for r in records] == pids
    for i, (r, (lat, lon, alt)) in enumerate(zip(records, config.homes_geodetic())):
        folder = workdir / f"instance_{i}"
        assert r["argv"] == [str(build / "bin" / "px4"), "-i", str(i), "-d", str(build / "etc")]
        assert r["cwd"] == str(folder)
        assert r["env"] == {"PX4_SYS_AUTOSTART": "10040", "PX4_SIM_MODEL": "sihsim_quadx",
                            "PX4_HOME_LAT": f"{lat:.7f}", "PX4_HOME_LON": f"{lon:.7f}", "PX4_HOME_ALT": f"{alt:.2f}",
                            "PX4_PARAM_COM_DISARM_LAND": "1"}
        assert (folder / "out.log").read_text() == "stand-in px4 out\n"
        assert (folder / "err.log").read_text() == "stand-in px4 err\n"
        assert (folder / "stopped").read_text() == str(int(signal.SIGINT))  # asked to stop, by its PID
    assert not any(_alive(pid) for pid in pids)
    assert fleet.pids == []


def test_an_instance_that_ignores_sigint_is_killed(build, tmp_path, started, monkeypatch):
    monkeypatch.setenv("STANDIN_IGNORE_SIGINT", "1")
    fleet = Px4Fleet(build, px4_instances(FleetConfig.from_dict(_fleet_data(2))))
    fleet.start(tmp_path / "work")
    try:
        records = _records(tmp_path / "work", 2)
    finally:
        fleet.stop(grace_s=0.2)
    assert not any(_alive(r["pid"]) for r in records)
    assert not list((tmp_path / "work").rglob("stopped"))  # it never stopped by itself


def test_sitl_px4_command_runs_until_ctrl_c(build, tmp_path, started):
    fleet = _write(tmp_path / "fleet.yaml", _fleet_data(3))
    workdir = tmp_path / "work"
    proc = subprocess.Popen(cli("sitl", "px4", "--fleet", str(fleet), "--build", str(build), "--workdir",
                                str(workdir)), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        records = _records(workdir, 3)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    for i, r in enumerate(records):
        assert f"instance {i} (px4-{i}): pid {r['pid']}, sysid {i + 1}, udpin://127.0.0.1:{14540 + i}," in out
        assert (workdir / f"instance_{i}" / "stopped").exists()
    assert "stopped 3 PX4 instance(s)" in out
    assert not any(_alive(r["pid"]) for r in records)


def test_sitl_px4_command_ends_when_every_instance_has_ended(build, tmp_path, monkeypatch):
    monkeypatch.setenv("STANDIN_EXIT", "3")
    workdir = tmp_path / "work"
    result = run_cli("sitl", "px4", "--fleet", str(_write(tmp_path / "fleet.yaml", _fleet_data(2))), "--build",
                     str(build), "--workdir", str(workdir))
    assert result.returncode == 2
    assert "every PX4 instance ended on its own" in _one_error_line(result)
    for i in range(2):
        assert f"instance {i} (px4-{i}) ended with exit code 3; see {workdir / f'instance_{i}' / 'err.log'}" \
            in result.stderr
        assert (workdir / f"instance_{i}" / "err.log").read_text() == "stand-in px4 err\n"


def test_sitl_px4_mistakes_are_one_line(build, tmp_path, started):
    fleet = _write(tmp_path / "fleet.yaml", _fleet_data(2))
    wrong = _fleet_data(2)
    wrong["vehicles"][1]["sysid"] = 5
    for args, message in ((["--fleet", str(fleet), "--build", str(tmp_path / "nowhere")], "make px4_sitl_default"),
                          (["--fleet", str(fleet), "--build", str(tmp_path)], "has no executable bin/px4"),
                          (["--fleet", str(_write(tmp_path / "wrong.yaml", wrong)), "--build", str(build)],
                           "set its sysid: 2")):
        result = run_cli("sitl", "px4", *args, "--workdir", str(tmp_path / "work"))
        assert result.returncode == 2, result.stderr
        assert message in _one_error_line(result)
    assert started() == []


def test_fly_with_a_px4_section_checks_it_before_anything_starts(build, tmp_path, started):
    formation = str(diamond_file(tmp_path / "f.json", 2))
    wrong = _fleet_data(2, sitl={"kind": "px4", "build": str(build)})
    wrong["vehicles"][0]["url"] = "udpin://127.0.0.1:14600"
    for data, message in ((_fleet_data(2, sitl={"kind": "px4", "build": "no-such-build"}), "make px4_sitl_default"),
                          (_fleet_data(2, sitl={"kind": "px4", "biuld": str(build)}), "sitl.biuld: unknown field"),
                          (wrong, "set its url: udpin://127.0.0.1:14540")):
        result = run_cli("fly", "a diamond", "--fleet", str(_write(tmp_path / "fleet.yaml", data)),
                         "--formation", formation, "--missions", str(tmp_path / "m"))
        assert result.returncode == 2, result.stderr
        assert message in _one_error_line(result)
    assert started() == [] and not (tmp_path / "m").exists()


def test_fly_starts_the_px4_section_for_the_flight_and_stops_it(build, tmp_path, started, monkeypatch):
    """fly's own wiring, with the flight itself replaced: the stand-ins speak no MAVLink."""
    (tmp_path / "fleets").mkdir()
    fleet = _write(tmp_path / "fleets" / "fleet.yaml",
                   _fleet_data(2, sitl={"kind": "px4", "build": os.path.relpath(build, tmp_path / "fleets")}))
    seen: dict = {}

    async def fly_fleet(config, feed, options, make_plan, mission_dir, console, live, on_start, show):
        seen["records"] = _records(mission_dir / pipeline.PX4_DIR, 2)
        seen["alive"] = [_alive(r["pid"]) for r in seen["records"]]
        raise UserError("the stand-in PX4 speaks no MAVLink")

    monkeypatch.setattr(pipeline, "fly_fleet", fly_fleet)
    with pytest.raises(UserError, match="speaks no MAVLink"):
        pipeline.fly_show(["a diamond"], fleet, formation_paths=[diamond_file(tmp_path / "f.json", 2)], search={},
                          missions=tmp_path / "m",
                          options=FlightOptions(), dry_run=False, live=False, console=Console(file=io.StringIO()))
    assert seen["alive"] == [True, True]
    (mission,) = (tmp_path / "m").iterdir()
    homes = load_fleet(fleet).homes_geodetic()
    for i, r in enumerate(seen["records"]):
        folder = mission / "px4" / f"instance_{i}"
        assert r["cwd"] == str(folder) and r["argv"][0] == str(build / "bin" / "px4")
        assert r["env"]["PX4_HOME_LON"] == f"{homes[i, 1]:.7f}"
        assert (folder / "stopped").exists() and (folder / "err.log").read_text() == "stand-in px4 err\n"
    assert not any(_alive(r["pid"]) for r in seen["records"])
