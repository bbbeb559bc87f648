"""The shared options: every search and flight setting is a flag of each command that should take it (or
said why not), defaults to its dataclass field, and reaches the search or the flight as given."""

from __future__ import annotations

import dataclasses
import sys
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from clipswarm_gcs import cli, pipeline
from clipswarm_gcs.cli_options import FLIGHT, SEARCH, OptionGroup
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet.options import FlightOptions
from clipswarm_gcs.fleet.policy import Policy
from clipswarm_gcs.formation import find
from clipswarm_gcs.formation.params import FindOptions, SearchParams

TAKEN_BY: list[tuple[OptionGroup, tuple[str, ...]]] = [(SEARCH, ("formation", "plan", "fly")),
                                                       (FLIGHT, ("fly", "replay"))]
COMMANDS = typer.main.get_command(cli.cli).commands


def flags_of(command: str) -> dict[str, Any]:
    """--flag -> click parameter of a command (its options; arguments are left out)."""
    return {opt: p for p in COMMANDS[command].params for opt in p.opts if opt.startswith("--")}


@pytest.mark.parametrize("group,commands", TAKEN_BY, ids=["search", "flight"])
def test_every_field_is_a_flag_of_its_commands_or_said_why_not(group: OptionGroup, commands: tuple[str, ...]):
    fields = {f.name: source for source in group.sources for f in dataclasses.fields(source)}
    flagged = {flag.field: flag for flag in group.flags}
    assert len(flagged) == len(group.flags), "a field set by two flags"
    assert set(group.not_on_cli) <= set(fields), "a reason for a field that does not exist"
    for name, source in fields.items():
        if name in group.not_on_cli:
            assert name not in flagged, f"{source.__name__}.{name} has a flag and a reason not to"
            assert len(group.not_on_cli[name].split()) >= 4, f"{source.__name__}.{name}: say why it is no flag"
            continue
        assert name in flagged, f"{source.__name__}.{name} is no flag of {commands} and not listed as not"
        for command in commands:
            assert flagged[name].flag in flags_of(command), f"{command} lacks {flagged[name].flag}"


def test_plan_and_fly_take_every_search_option_formation_takes():
    search = {flag.flag for flag in SEARCH.flags}
    own = {"formation": {"--out"}, "plan": {"--formation", "--fleet", "--out", "--assignment", "--repair"}}
    assert set(flags_of("formation")) - {"--help"} == search | own["formation"]
    assert set(flags_of("plan")) - {"--help", "--no-repair"} == search | own["plan"]
    assert search <= set(flags_of("fly")) and "--contour" in flags_of("fly")


@pytest.mark.parametrize("group,commands", TAKEN_BY, ids=["search", "flight"])
def test_each_flag_defaults_to_its_field(group: OptionGroup, commands: tuple[str, ...]):
    defaults = {**dataclasses.asdict(FindOptions()), **dataclasses.asdict(SearchParams()),
                **dataclasses.asdict(FlightOptions())}
    for flag in group.flags:
        wanted = defaults[flag.field]
        for command in commands:
            assert flags_of(command)[flag.flag].default == getattr(wanted, "value", wanted), (command, flag.flag)
    assert flags_of("fly")["--policy"].default == Policy.REFORM.value and flags_of("fly")["--rate"].default == 20.0


@pytest.fixture
def searched(monkeypatch) -> list[dict[str, Any]]:
    """The keywords each command's search is called with; the search itself is not run."""
    calls: list[dict[str, Any]] = []

    def find_formations(prompts, console, **keywords):
        calls.append(keywords)
        raise UserError("searched")

    monkeypatch.setattr(find, "find_formations", find_formations)
    return calls


def run(monkeypatch, capsys, *args: str) -> str:
    monkeypatch.setattr(sys, "argv", ["clipswarm-gcs", *args])
    with pytest.raises(SystemExit) as done:
        cli.app()
    err = capsys.readouterr().err
    assert done.value.code == 2, err
    return err


def test_a_search_option_left_out_is_not_given_and_one_given_is_even_at_its_default(monkeypatch, capsys,
                                                                                    searched, tmp_path):
    run(monkeypatch, capsys, "formation", "a square", "--out", str(tmp_path / "f"))
    run(monkeypatch, capsys, "formation", "a square", "--out", str(tmp_path / "f"), "--method", "paper",
        "--population", "1600", "--contour", "hull", "--robots", "70")
    left_out, given = searched
    assert {k: left_out[k] for k in ("population", "contour", "robots", "lim")} == dict.fromkeys(
        ("population", "contour", "robots", "lim"))  # the search decides: Table 1, per prompt, the fleet
    assert (left_out["method"], left_out["seed"], left_out["batch_size"]) == ("race", 0, 64)
    assert (given["population"], given["contour"], given["robots"]) == (1600, "hull", 70)


def test_formation_plan_and_fly_search_with_the_same_options(monkeypatch, capsys, searched, tmp_path):
    options = ["--clip", "iou", "--precision", "fp32", "--device", "cpu", "--method", "paper", "--budget", "900",
               "--robots", "6", "--seed", "3", "--warm-start", "none", "--layout", "found", "--contour", "alpha",
               "--drawing", "lights", "--batch-size", "8", "--population", "300", "--iterations", "3",
               "--best", "7", "--sampled", "20", "--interior", "2", "--random", "40", "--lim", "1.5"]
    assert {o for o in options if o.startswith("--")} == {flag.flag for flag in SEARCH.flags}
    run(monkeypatch, capsys, "formation", "a star", *options, "--out", str(tmp_path / "f"))
    run(monkeypatch, capsys, "plan", "a star", *options, "--out", str(tmp_path / "p"))
    run(monkeypatch, capsys, "fly", "a star", *options, "--dry-run", "--missions", str(tmp_path / "m"))
    formation, plan, fly = searched
    assert formation.pop("on_iteration") is not None  # formation's own: it draws the search's snapshots
    assert formation["contour"] == "alpha" and formation["lim"] == 1.5 and formation["seed"] == 3
    for keywords in (plan, fly):  # the same, and what the fleet adds: its vehicles and their spacing
        assert {k: v for k, v in keywords.items() if k not in ("vehicles", "fleet_name", "spacing")} == formation
        assert keywords["vehicles"] == 8 and 0 < keywords["spacing"] < 1
    assert not any(tmp_path.iterdir()), "nothing is written before the search"


def test_flight_options_reach_fly_and_replay_fly_checked(monkeypatch, capsys, tmp_path):
    flown: list[FlightOptions] = []

    def fly_show(*args, options, **keywords):
        flown.append(options)
        raise UserError("flown")

    def refly_record(*args, options, **keywords):
        flown.append(options)
        raise UserError("flown")

    monkeypatch.setattr(pipeline, "fly_show", fly_show)
    monkeypatch.setattr(pipeline, "refly_record", refly_record)
    given = ["--policy", "land-all", "--rate", "10", "--max-deviation", "2", "--link-timeout", "2.5",
             "--connect-timeout", "5", "--preflight-timeout", "6", "--min-battery", "55"]
    assert {o for o in given if o.startswith("--")} == {flag.flag for flag in FLIGHT.flags}
    run(monkeypatch, capsys, "fly", "a square")
    run(monkeypatch, capsys, "fly", "a square", *given)
    run(monkeypatch, capsys, "replay", str(tmp_path), "--fly", *given)
    default, on_fly, on_replay = flown
    assert default == FlightOptions()
    wanted = FlightOptions(policy=Policy.LAND_ALL, rate_hz=10.0, max_deviation_m=2.0, link_timeout_s=2.5,
                           connect_timeout_s=5.0, preflight_timeout_s=6.0, min_battery_pct=55.0)
    assert on_fly == wanted and on_replay == wanted


def test_help_groups_the_shared_options_under_their_headings():
    paper = "Search, --method paper only"
    for command, panels in (("formation", ["Search", paper]), ("plan", ["Search", paper]),
                            ("fly", ["Search", paper, "Flight"]), ("replay", ["Flight, with --fly"])):
        done = CliRunner().invoke(cli.cli, [command, "--help"], env={"COLUMNS": "160"})
        assert done.exit_code == 0, done.output
        for panel in panels:
            assert f"─ {panel}" in done.output, (command, panel)
    fly = CliRunner().invoke(cli.cli, ["fly", "--help"], env={"COLUMNS": "160"}).output
    assert "--contour" in fly and "[default: 1600]" in fly and "per prompt" in fly
