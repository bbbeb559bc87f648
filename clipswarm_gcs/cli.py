"""The `clipswarm-gcs` command line: wiring only, no logic.

Each subcommand is one stage of text -> formation -> plan -> flight -> record,
so that each can be run alone. User mistakes (`UserError`) become one line on
stderr and exit code 2; usage mistakes (unknown option or command, bad or
missing value) become click's error line, after the usage line and `--help`
hint where click gives them, and exit code 2 too.
"""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import Any, Optional

import typer

from clipswarm_gcs.cli_options import with_flight, with_search
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet.options import FlightOptions
from clipswarm_gcs.sitl.layout import DEFAULT_GRID_SPACING
from clipswarm_gcs.view import DEFAULT_HOST, DEFAULT_PORT

cli = typer.Typer(
    name="clipswarm-gcs",
    help="Turn a sentence into a drone-swarm formation (CLIPSwarm) and fly it on PX4.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

_VIEW_HOST = typer.Option(DEFAULT_HOST, help="With --view: address the page listens on (loopback: this machine "
                                              "only; 0.0.0.0 lets other machines watch).")
_VIEW_PORT = typer.Option(DEFAULT_PORT, help="With --view: port of the page (0: any free port).")


def _view_address(host: str, port: int) -> tuple[str, int]:
    """--view-host and --view-port, checked before any long work: the view binds only after the search
    and plan, and a bad address must not cost them."""
    if not host.strip():
        raise UserError("--view-host is empty; give an address, e.g. 127.0.0.1 (this machine only) or 0.0.0.0")
    if not 0 <= port <= 65535:
        raise UserError(f"--view-port {port} must be 0..65535 (0: any free port)")
    return host, port


@cli.command("formation")
@with_search
def formation(
    prompt: str = typer.Argument(..., help="What the swarm should draw, e.g. \"a diamond\"."),
    out: Path = typer.Option(Path("runs/formation"), help="Folder for formation.json and the figures."),
    *,
    search: dict[str, Any],
) -> None:
    """Search for the formation whose drawing best matches PROMPT (CLIPSwarm)."""
    from rich.console import Console

    from clipswarm_gcs.formation.figures import is_snapshot, write_figures
    from clipswarm_gcs.formation.find import find_formations

    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} is a file; pass a folder")
    snapshots = {}

    def snapshot(step) -> None:
        if is_snapshot(step):
            snapshots[step.iteration] = step.best_positions

    [result] = find_formations([prompt], Console(stderr=True), on_iteration=snapshot, **search)
    path = result.save(out / "formation.json")
    figures = write_figures(out, result, snapshots)
    print(f"{result.score:.4f} for {prompt!r} ({result.scorer}, seed {search['seed']}): {path}, "
          f"{', '.join(f.name for f in figures)}")


sitl = typer.Typer(help="Simulated PX4 vehicles to fly the ground station against.", no_args_is_help=True)
cli.add_typer(sitl, name="sitl")


@sitl.command("fake")
def sitl_fake(
    count: int = typer.Option(3, "--count", "-n", help="Vehicles to start; vehicle i has sysid i+1."),
    port_base: int = typer.Option(14540, help="Vehicle i sends to PORT_BASE+i, from vehicle 10 on all to PORT_BASE+9 "
                                              "as PX4 (MAVSDK: udpin://127.0.0.1:PORT)."),
    single_port: bool = typer.Option(False, help="All vehicles send to PORT_BASE, told apart by sysid "
                                                 "(as PX4 past 10 instances)."),
    bind_base: int = typer.Option(14580, help="Vehicle i binds BIND_BASE+i, shared where vehicles send to one port "
                                              "(from vehicle 10 on, or --single-port); 0 picks free ports."),
    spacing: float = typer.Option(DEFAULT_GRID_SPACING, help="Metres between vehicles on the grid of home positions, "
                                                             "centred on PX4 SITL's default home (as generated fleet "
                                                             "files lay them out)."),
    fault: Optional[list[str]] = typer.Option(
        None, help="SYSID:key=value,... or all:key=value,... (repeatable), e.g. 2:refuse_arming=true, "
                   "all:packet_loss_pct=5, 3:link_lost_at=20,link_back_at=30. Keys: link_lost_at, link_back_at, "
                   "packet_loss_pct, refuse_arming, refuse_offboard, ack_delay_s, gps_lost_at, gps_back_at, "
                   "battery_pct (times in s after start)."),
    param: Optional[list[str]] = typer.Option(
        None, help="NAME=VALUE PX4 parameter for every vehicle at boot (repeatable), e.g. MIS_TAKEOFF_ALT=5."),
    seed: int = typer.Option(0, help="Seed of the simulated packet loss: same seed, same losses."),
    view: bool = typer.Option(False, "--view", help="Serve a live 3D web page of where the fake vehicles really "
                                                    "are (the simulation's truth) and print its URL."),
    view_host: str = _VIEW_HOST,
    view_port: int = _VIEW_PORT,
) -> None:
    """Start COUNT fake PX4 autopilots on 127.0.0.1 and print where each talks; Ctrl-C stops them."""
    from rich.console import Console
    from rich.table import Table

    from clipswarm_gcs.sitl.fake.faults import fault_assignments
    from clipswarm_gcs.sitl.fake.fleet import FakeFleet, serve, sitl_specs
    from clipswarm_gcs.sitl.fake.params import param_assignments

    address = _view_address(view_host, view_port)
    try:
        faults = fault_assignments(fault or [], list(range(1, count + 1)))
        specs = sitl_specs(count, port_base=port_base, bind_base=bind_base, single_port=single_port,
                           spacing_m=spacing, faults=faults, params=param_assignments(param or []))
        fleet = FakeFleet(specs, seed=seed)
    except ValueError as err:
        raise UserError(str(err)) from None

    def show(fleet: FakeFleet) -> None:
        table = Table(title=f"{count} fake PX4 vehicle(s) at {fleet.origin.alt:.0f} m AMSL; Ctrl-C stops them")
        for column in ("sysid", "listens on", "sends to (MAVSDK URL)", "home lat, lon"):
            table.add_column(column, no_wrap=True)
        for e in fleet.endpoints:
            table.add_row(str(e.sysid), f"{e.bind[0]}:{e.bind[1]}", f"udpin://{e.gcs[0]}:{e.gcs[1]}",
                          f"{e.home.lat:.7f}, {e.home.lon:.7f}")
        console = Console()
        console.print(table)
        for sysid, f in sorted(faults.items()):
            console.print(f"sysid {sysid} faults: " + " ".join(f"{k}={v}" for k, v in
                                                                f.model_dump(exclude_defaults=True).items()))
        if view:
            from clipswarm_gcs.view.server import ViewServer
            from clipswarm_gcs.view.truth import FakeFleetSource

            url = viewing.enter_context(ViewServer(FakeFleetSource(fleet), *address)).url
            console.print(f"view: {url} (the fake vehicles' truth)")

    try:
        with contextlib.ExitStack() as viewing:
            serve(fleet, show)
    except OSError as err:
        raise UserError(f"{err}; is a PX4 SITL or another fake running? pick --port-base/--bind-base") from None
    print(f"stopped {count} vehicle(s)")


@sitl.command("px4")
def sitl_px4(
    fleet: Path = typer.Option(..., help="Fleet/show YAML: instance i starts at the home of vehicle i, which "
                                         "needs PX4's sysid i+1 and port (14540+i; 14549 from instance 10)."),
    build: Optional[Path] = typer.Option(
        None, help="PX4's build folder, holding bin/px4 (`make px4_sitl_default` in PX4-Autopilot makes "
                   "build/px4_sitl_default; SIH is part of it). Default: the fleet file's sitl.build, "
                   "else $CLIPSWARM_PX4_BUILD."),
    workdir: Optional[Path] = typer.Option(
        None, help="Folder for the instances' working directories instance_<i> (parameters, logs, "
                   "out.log, err.log). Default: the build folder, as PX4's own scripts do."),
) -> None:
    """Start one PX4 SITL SIH instance per vehicle of FLEET at its home and print where each talks;
    Ctrl-C stops them (by their PIDs)."""
    from clipswarm_gcs.pipeline import load_fleet
    from clipswarm_gcs.sitl.px4_fleet import Px4Fleet, Px4Instance, instance_folder, px4_fleet, serve

    px4 = px4_fleet(load_fleet(fleet), build, given_as=f"--build or sitl.build in {fleet}")
    folder = workdir.resolve() if workdir else px4.build

    def show(running: Px4Fleet) -> None:
        print(f"{len(running.instances)} PX4 SITL SIH instance(s) from {running.build}; Ctrl-C stops them")
        for inst, pid in zip(running.instances, running.pids):
            lat, lon, alt = inst.home
            print(f"instance {inst.index} ({inst.name}): pid {pid}, sysid {inst.sysid}, {inst.url}, "
                  f"home {lat:.7f} {lon:.7f} {alt:.2f} m, in {instance_folder(folder, inst)}", flush=True)

    def ended(inst: Px4Instance, code: int) -> None:
        print(f"instance {inst.index} ({inst.name}) ended with exit code {code}; see "
              f"{instance_folder(folder, inst) / 'err.log'}", file=sys.stderr, flush=True)

    serve(px4, folder, show, ended)
    print(f"stopped {len(px4.instances)} PX4 instance(s)")


@cli.command("plan")
@with_search
def plan(
    prompts: Optional[list[str]] = typer.Argument(
        None, help="What the swarm should draw, one formation per prompt, flown in order (searched first)."),
    formation: Optional[list[Path]] = typer.Option(
        None, "--formation", help="formation.json from `clipswarm-gcs formation` (repeat for a sequence); "
                                  "skips the search."),
    fleet: Optional[Path] = typer.Option(
        None, help="Fleet/show YAML: vehicles, show geometry, limits. "
                   "Default: 8 fake vehicles (sitl/fleet-fake.yaml)."),
    out: Path = typer.Option(Path("plans/show"), help="Folder for plan.json, skybrush.zip, plan.png and the "
                                                      "formations searched (formation.json; formation-1.json ... "
                                                      "for several)."),
    assignment: str = typer.Option(
        "sum", help="sum: least total squared distance (straight synchronised moves then keep apart, CAPT); "
                    "bottleneck: shortest longest flight first, then least total."),
    repair: bool = typer.Option(
        True, help="Put vehicles whose straight moves would pass too close on separate layers; "
                   "--no-repair refuses such plans instead."),
    *,
    search: dict[str, Any],
) -> None:
    """Turn formations into a checked flight plan for the fleet (dry run: nothing flies)."""
    from rich.console import Console

    from clipswarm_gcs.pipeline import find_or_load, load_fleet, save_formations
    from clipswarm_gcs.planning.export import safety_table, violations_text, write_outputs
    from clipswarm_gcs.planning.planner import PlanOptions, plan_show

    if bool(prompts) == bool(formation):
        raise UserError("give either prompts or --formation files (not both)")
    options = PlanOptions(assignment=assignment, repair=repair)
    if fleet:
        config = load_fleet(fleet)
    else:
        from clipswarm_gcs.sitl.section import demo_fleet

        config = demo_fleet()
    shapes = find_or_load(prompts or [], formation or [], search, config, fleet, Console(stderr=True))
    result = plan_show(config, shapes, options)
    console = Console()
    console.print(safety_table(result.safety, result.names))
    if not result.safety.ok:
        console.print(violations_text(result.safety, result.names))
    paths = list(write_outputs(result, out).values())  # a plan refused writes nothing
    if prompts:  # the formations searched for it; files given are where they are
        paths += save_formations(shapes, out)
    console.print(f"{int(result.active.sum())} vehicles, {result.duration:.1f} s, "
                  f"{' > '.join(p.name for p in result.phases)}: {', '.join(map(str, paths))}")


@cli.command("fly")
@with_flight()
@with_search
def fly(
    prompts: Optional[list[str]] = typer.Argument(
        None, help="What the swarm should draw, e.g. \"a diamond\"; several: a show of one formation per "
                   "prompt, flown in order, each held for the fleet file's show.hold."),
    fleet: Optional[Path] = typer.Option(
        None, help="Fleet/show YAML (vehicles with url + sysid, a `sitl:` section of fake or PX4 SITL "
                   "vehicles started for the run; show; limits). "
                   "Default: 8 fake vehicles started for the run (sitl/fleet-fake.yaml)."),
    formation: Optional[list[Path]] = typer.Option(
        None, "--formation", help="formation.json to fly (repeat for a show); skips the search. Prompts, if "
                                  "given, name them, one each."),
    missions: Path = typer.Option(Path("missions"), help="Folder for the mission record (one sub-folder per run)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Search, plan and export only; connect to nothing."),
    live: bool = typer.Option(True, help="Live table of the vehicles (only on a terminal)."),
    view: bool = typer.Option(False, "--view", help="Serve a live 3D web page of the flight and print its URL "
                                                    "(read-only; the flight never waits for it)."),
    view_host: str = _VIEW_HOST,
    view_port: int = _VIEW_PORT,
    *,
    search: dict[str, Any],
    flight: FlightOptions,
) -> None:
    """Search a formation for each of PROMPTS, plan the show from the vehicles' positions and fly it; record
    everything."""
    from rich.console import Console

    from clipswarm_gcs.pipeline import fly_show

    address = _view_address(view_host, view_port)
    result = fly_show(prompts or [], fleet, formation_paths=formation or [], search=search, missions=missions,
                      options=flight, dry_run=dry_run, live=live, console=Console(stderr=True),
                      view=address if view else None)
    raise typer.Exit(result.exit_code)


@cli.command("replay")
@with_flight(panel="Flight, with --fly")
def replay(
    record: Path = typer.Argument(..., help="A mission folder (missions/<run>) or its record.jsonl."),
    out: Optional[Path] = typer.Option(None, help="Folder for the plots [<mission folder>/replay]."),
    plots: bool = typer.Option(True, help="Draw planned vs flown tracks and the tracking error (PNG)."),
    animate: Optional[Path] = typer.Option(None, help="Also render the formation over time: a .gif or .mp4."),
    fps: float = typer.Option(10.0, help="Frames per second of the animation."),
    truth: Optional[Path] = typer.Option(None, help="A simulator's ground truth to judge the flight by as well "
                                                    "(lines 'unix_time instance n e d') [<mission folder>/"
                                                    "truth.txt.gz if there is one]."),
    fly_again: bool = typer.Option(False, "--fly", help="Fly the record's setpoints again on --fleet."),
    fleet: Optional[Path] = typer.Option(None, help="With --fly: the fleet to fly on [built-in fake fleet]."),
    missions: Path = typer.Option(Path("missions"), help="With --fly: folder for the new mission record."),
    live: bool = typer.Option(True, help="With --fly: live table of the vehicles."),
    view: bool = typer.Option(False, "--view", help="Serve the mission as a 3D web page to play and scrub "
                                                    "(instead of the plots; Ctrl-C stops it); with --fly, "
                                                    "a live page of the new flight."),
    view_host: str = _VIEW_HOST,
    view_port: int = _VIEW_PORT,
    *,
    flight: FlightOptions,
) -> None:
    """Show what was planned against what was flown (tracking errors, plots, animation), or fly it again."""
    from rich.console import Console

    from clipswarm_gcs.mission.report import replay_report

    console = Console(stderr=True)
    address = _view_address(view_host, view_port)
    if view and not fly_again:
        from clipswarm_gcs.view.server import serve_record

        serve_record(record, *address, console)
        return
    if fly_again:
        from clipswarm_gcs.pipeline import refly_record

        result = refly_record(record, fleet, missions=missions, options=flight, live=live, console=console,
                              view=address if view else None)
        raise typer.Exit(result.exit_code)
    replay_report(record, out=out, plots=plots, animation=animate, fps=fps, console=console, truth=truth)


# The ClickException base of the click that typer parses with: the click package up to typer 0.25,
# typer's own copy (typer._click) from 0.26 on. Taken from typer's public BadParameter, it is right for both.
_ClickException: type[Exception] = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")


def app() -> None:
    """Console-script entry point: run the CLI, report user and usage errors without a traceback.

    Standalone mode is off so that `UserError` reaches this handler; click's own handling is then
    redone here, with whichever click typer brings.
    """
    try:
        code = cli(standalone_mode=False)
    except UserError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    except _ClickException as err:
        err.show()
        sys.exit(err.exit_code)
    except typer.Abort:
        print("aborted", file=sys.stderr)
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)
