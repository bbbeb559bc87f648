"""The application pipeline, text -> formation -> plan -> flight -> record: the `fly` and
`replay --fly` commands, and the formations `plan` and `fly` both search for or load
(`find_or_load`) and save (`save_formations`).

Order matters for safety: everything a user can get wrong (fleet file, fault settings,
scorer, prompt, formation, plan) is checked before any vehicle is touched; the plan is
made from where the vehicles really stand (read after connecting), checked, exported and
recorded before anything is armed. Then the fleet manager flies it, telling one flight feed
every event, setpoint and telemetry sample: the record keeps them all, the screen shows a live
table, and a caller's own sinks (a live view) get them too.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.table import Table

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet_file import FleetConfig, fleet_document
from clipswarm_gcs.fleet.display import FleetDisplay
from clipswarm_gcs.fleet.events import FlightFeed, FlightSink
from clipswarm_gcs.fleet.manager import FleetManager, FlightInterrupted, FlightOptions, FlightReport, check_flyable
from clipswarm_gcs.fleet.policy import Policy
from clipswarm_gcs.fleet.preflight import PreflightCheck, StartState
from clipswarm_gcs.fleet.stream import PlanPath
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.mission.analysis import TrackingError, touchdowns, tracking_errors
from clipswarm_gcs.mission.record import RECORD_NAME, MissionRecord, MissionWriter, new_mission_dir
from clipswarm_gcs.mission.report import print_errors
from clipswarm_gcs.planning.export import write_outputs
from clipswarm_gcs.planning.types import Plan
from clipswarm_gcs.reformer import ShowReform

if TYPE_CHECKING:
    from clipswarm_gcs.sitl.fake.fleet import FakeFleet
    from clipswarm_gcs.sitl.px4_fleet import Px4Fleet

EXIT_OK, EXIT_ABORTED, EXIT_INTERRUPTED = 0, 3, 130
ViewAt = tuple[str, int]
"""Where a live web view of the flight listens: host, port (0: any free port)."""
PX4_DIR = "px4"
"""Sub-folder of a mission folder where PX4 SITL instances started for it work and log."""


@dataclass
class MissionResult:
    mission_dir: Path
    outcome: str  # completed | aborted | interrupted | planned (dry run)
    exit_code: int
    report: FlightReport | None = None
    errors: list[TrackingError] = field(default_factory=list)
    touchdowns: dict[int, float] = field(default_factory=dict)  # sysid -> metres from home


def load_fleet(path: str | Path) -> FleetConfig:
    """Read and validate a fleet/show YAML file. One that asks for simulated vehicles (a `sitl:`
    section) is read by the SITL wing, which owns that section and lays out their vehicles."""
    data = fleet_document(path)
    if data.get("sitl") is None:
        return FleetConfig.from_dict(data, source=str(path))
    from clipswarm_gcs.sitl.section import sitl_fleet_config

    return sitl_fleet_config(data, path)


def read_fleet(path: Path | None) -> tuple[FleetConfig, str]:
    """The fleet file and its text (None: the built-in fake fleet, as sitl/fleet-fake.yaml holds)."""
    if path is None:
        import yaml

        from clipswarm_gcs.sitl.section import demo_fleet

        config = demo_fleet()
        text = yaml.safe_dump(config.to_dict(), sort_keys=False)
    else:
        config, text = load_fleet(path), path.read_text()
    check_flyable(config, str(path or "built-in fleet"))
    return config, text


def at_real_homes(config: FleetConfig, start: StartState) -> FleetConfig:
    """The fleet file with each vehicle's home moved to where it really booted (its NED origin)."""
    return config.at_homes(dict(zip(start.sysids, start.origins)))


def plan_for(config: FleetConfig, formations: Sequence[Formation], start: StartState | None = None) -> Plan:
    """The show plan through `formations`: from the fleet file's homes (dry run) or from the vehicles'
    real positions."""
    from clipswarm_gcs.planning.planner import plan_show

    if start is None:
        return plan_show(config, list(formations))
    return plan_show(at_real_homes(config, start), list(formations), starts=start.positions)


def formation_names(count: int) -> list[str]:
    """Where a plan or mission folder keeps its formations: formation.json for one (as `formation` writes
    it), formation-1.json ... in flying order for several."""
    return ["formation.json"] if count == 1 else [f"formation-{k + 1}.json" for k in range(count)]


def find_or_load(prompts: Sequence[str], formation_paths: Sequence[Path], search: dict[str, Any],
                 config: FleetConfig, fleet_path: Path | None, console: Console) -> list[Formation]:
    """The formations of a show (`plan`, `fly`): the files `formation_paths`, else one searched for each
    of `prompts` with `search` (`find_formations`' keywords), for the fleet's vehicles and spacing."""
    if formation_paths:
        return [Formation.load(p) for p in formation_paths]
    from clipswarm_gcs.formation.find import find_formations
    from clipswarm_gcs.planning.geometry import required_spacing

    found = find_formations(prompts, console, vehicles=len(config.vehicles),
                            fleet_name=str(fleet_path or "the built-in fleet"),
                            spacing=required_spacing(config.show, config.limits), **search)
    for f in found:
        console.print(f"formation {f.prompt!r}: {f.robots} robots, score {f.score:.4f} ({f.scorer}), "
                      f"light {f.colour.name}")
    return found


def save_formations(formations: Sequence[Formation], folder: Path) -> list[Path]:
    """Each formation into `folder`, named by `formation_names`."""
    return [f.save(folder / name) for f, name in zip(formations, formation_names(len(formations)))]


def preflight_table(checks: list[PreflightCheck]) -> Table:
    table = Table(title="preflight", header_style="bold")
    for col in ("id", "name", "battery", "home offset", "result"):
        table.add_column(col)
    for c in checks:
        table.add_row(str(c.sysid), c.name, "-" if c.battery_pct is None else f"{c.battery_pct:.0f}%",
                      "-" if c.home_offset_m is None else f"{c.home_offset_m:.2f} m",
                      "[green]ok[/]" if c.ok else f"[red]{'; '.join(c.problems)}[/]")
    return table


def simulated_fleet(config: FleetConfig) -> FakeFleet | Px4Fleet | None:
    """The fleet the file's `sitl:` section asks for, checked (faults, build, sysids, ports), not started."""
    if config.sitl is None:
        return None
    from clipswarm_gcs.sitl.launch import sitl_fleet

    return sitl_fleet(config)


@contextlib.contextmanager
def simulated_fleet_for(config: FleetConfig, mission_dir: Path, console: Console) -> Iterator[None]:
    """Run the file's `sitl:` fleet (if any) for the duration of the block; PX4 SITL instances work
    and log in `mission_dir/px4/instance_<i>`."""
    fleet = simulated_fleet(config)
    with contextlib.ExitStack() as running:
        if fleet is not None:
            from clipswarm_gcs.sitl.px4_fleet import Px4Fleet

            if isinstance(fleet, Px4Fleet):
                running.enter_context(fleet.running(mission_dir / PX4_DIR))
                console.print(f"PX4 SITL: {len(fleet.instances)} instances started (pids "
                              f"{', '.join(map(str, fleet.pids))}), logs in {mission_dir / PX4_DIR}", style="dim")
            else:
                try:
                    running.enter_context(fleet)
                except OSError as err:
                    raise UserError(f"cannot start the fake fleet: {err}") from None
                console.print(f"fake fleet: {len(config.vehicles)} vehicles started (sitl: fake)", style="dim")
        yield


async def fly_fleet(config: FleetConfig, feed: FlightFeed, options: FlightOptions,
                    make_plan: Callable[[StartState], Plan], mission_dir: Path, console: Console,
                    live: bool = True, on_start: Callable[[FleetManager], None] | None = None,
                    show: ShowReform | None = None) -> FlightReport:
    """Connect, preflight, plan from the real positions, export, record, fly.

    Everything the flight tells goes to `feed` (the record and a caller's sinks) and to the screen's
    table, the plan too (`FlightSink.plan`) before anything is armed; `on_start` gets the manager
    before it connects, whose `states()` are every connected vehicle's latest state. Under the
    `reform` policy, with the `show` to re-form, vehicles that fail preflight stay on the ground and
    the others fly the show re-drawn for them (if at least `show.min_vehicles` are left)."""
    async with FleetManager(config, feed, options) as fm:
        display = FleetDisplay(fm.states, feed.now, console=console, enabled=live,
                               warn_error_m=options.max_deviation_m / 2)
        feed.add(display)
        if on_start is not None:
            on_start(fm)

        async def refresh() -> None:
            while True:
                display.update()
                await asyncio.sleep(0.25)

        with display:
            painter = asyncio.create_task(refresh(), name="display")
            try:
                feed.message(f"connecting to {len(config.vehicles)} vehicles ...")
                await fm.connect()
                checks = await fm.preflight()
                failed = [c for c in checks if not c.ok]
                reforming = (show is not None and options.policy is Policy.REFORM
                             and not any(c.misconfigured for c in failed))
                if failed and not (reforming and len(checks) - len(failed) >= config.show.min_vehicles):
                    await fm.refuse_preflight(checks)
                    console.print(preflight_table(checks))
                    bad = [f"{c.name}: {', '.join(c.problems)}" for c in failed]
                    short = (f" ({len(checks) - len(failed)} left, the show needs show.min_vehicles "
                             f"{config.show.min_vehicles})" if reforming else "")
                    raise UserError(f"preflight failed for {len(bad)} of {len(checks)} vehicles{short}, nothing "
                                    f"was armed: {'; '.join(bad[:5])}")
                feed.message("preflight ok; planning from the vehicles' positions ...")
                feed.phase("planning", 0.0)
                # Planning and its export take seconds: off the loop, so telemetry keeps flowing.
                plan = await asyncio.to_thread(make_plan, fm.start_state())
                if failed:
                    assert show is not None
                    console.print(preflight_table(checks))
                    fm.drop_before_show(failed)
                    plan = await asyncio.to_thread(show.before_take_off, plan, [c.sysid for c in checks if c.ok])
                feed.plan(plan.to_dict())
                await asyncio.to_thread(write_outputs, plan, mission_dir)  # refuses an unsafe plan
                feed.message(f"plan: {plan.duration:.0f} s, {int(plan.active.sum())} vehicles fly; "
                             f"{', '.join(p.name for p in plan.phases)}")
                return await fm.fly(PlanPath(plan), None if show is None else show.reformer(plan))
            finally:
                painter.cancel()
                await asyncio.gather(painter, return_exceptions=True)


def run_flight(config: FleetConfig, fleet_path: Path | None, fleet_text: str,
               make_plan: Callable[[StartState], Plan], mission_dir: Path, options: FlightOptions,
               meta: dict[str, Any], console: Console, live: bool = True, view: ViewAt | None = None,
               sinks: Sequence[FlightSink] = (), show: ShowReform | None = None) -> MissionResult:
    """Fly one mission into `mission_dir/record.jsonl`, with the fake fleet if the file asks for one,
    a live web view of it if `view` says where to serve one, and the caller's own `sinks` (best effort)."""
    record = MissionWriter(mission_dir / RECORD_NAME, meta=meta)
    record.fleet(fleet_path, fleet_text, config.to_dict())
    feed = FlightFeed(record.now, [record, *sinks])
    outcome, report = "crashed", None
    try:
        with simulated_fleet_for(config, mission_dir, console), contextlib.ExitStack() as viewing:
            on_start: Callable[[FleetManager], None] | None = None
            if view is not None:
                from clipswarm_gcs.view.live import serve_live
                from clipswarm_gcs.view.scene import fleet_scene

                watching = viewing.enter_context(serve_live(fleet_scene(config, mission_dir.name), *view, console))
                feed.add(watching)
                on_start = watching.watch
            report = asyncio.run(fly_fleet(config, feed, options, make_plan, mission_dir, console, live, on_start,
                                           show))
        outcome = report.outcome
    except UserError as err:
        outcome = "refused"
        feed.event("refused", reason=str(err))
        raise
    except FlightInterrupted as err:
        outcome = "interrupted"
        feed.event("interrupted", reason=str(err))
        console.print(f"{err}; mission record: {mission_dir / RECORD_NAME}", style="yellow")
        return MissionResult(mission_dir, outcome, EXIT_INTERRUPTED)
    finally:
        summary: dict[str, Any] = {}
        if outcome not in ("crashed", "refused") and report is not None:
            summary = {"landed": report.landed, "unaccounted": report.unaccounted, "faults": report.faults,
                       "decisions": report.decisions, "stream": report.streamed}
        record.close(outcome, **summary)
    flown = MissionRecord.load(record.path)
    code = {"completed": EXIT_OK, "interrupted": EXIT_INTERRUPTED}.get(outcome, EXIT_ABORTED)
    return MissionResult(mission_dir, outcome, code, report, tracking_errors(flown), touchdowns(flown))


def print_result(result: MissionResult, config: FleetConfig, console: Console) -> None:
    r = result.report
    names = {v.sysid: v.name for v in config.vehicles}
    if result.errors:
        print_errors(console, result.errors, names, result.touchdowns, config.limits.tracking_allowance)
    if r is not None:
        for text in r.faults:
            console.print(f"fault: {text}", style="red")
        for text in r.decisions:
            console.print(f"decision: {text}", style="yellow")
        if r.unaccounted:
            console.print(f"NOT landed or out of reach: {', '.join(names[s] for s in r.unaccounted)}; "
                          "their own failsafe is in charge: check them", style="bold red")
        for sid, why in r.dropped.items():
            console.print(f"dropped out: {names[sid]}: {why}", style="yellow")
        for sink in r.failed_sinks:
            console.print(f"{sink} failed in flight and was dropped (the record says why)", style="yellow")
    console.print(f"mission record: {result.mission_dir / RECORD_NAME}")
    if r is not None:
        dropped = (f"; {len(r.dropped)} dropped out ({', '.join(names[s] for s in r.dropped)}), the show went on "
                   "without them" if r.dropped and result.outcome == "completed" else "")
        console.print(f"{result.outcome}: {len(r.landed)} landed and disarmed{dropped}; "
                      f"{int(r.streamed.get('ticks', 0))} setpoint ticks at {r.streamed.get('rate_hz', 0):g} Hz "
                      f"({int(r.streamed.get('late_ticks', 0))} late)")


def fly_show(prompts: Sequence[str], fleet_path: Path | None, *, formation_paths: Sequence[Path],
             search: dict[str, Any], missions: Path, options: FlightOptions, dry_run: bool, live: bool,
             console: Console, view: ViewAt | None = None) -> MissionResult:
    """`clipswarm-gcs fly`: search (or load) the formations, then plan and fly the show (or only plan it).

    A show flies its formations in order, each held for the fleet file's `show.hold`. With
    `formation_paths`, `prompts` only name them (one each, or none). `search` are
    `find_formations`' settings (scorer, seed, method, warm start, Algorithm 1's): one scorer
    searches every prompt."""
    if formation_paths and prompts and len(prompts) != len(formation_paths):
        raise UserError(f"{len(prompts)} prompts for {len(formation_paths)} --formation files: give one prompt "
                        "per file (it names the formation) or none")
    if not formation_paths and not prompts:
        raise UserError("nothing to fly: give a prompt (or several) or --formation FILE")
    config, text = read_fleet(fleet_path)
    if not dry_run:
        simulated_fleet(config)  # checked now, not after the search
    formations = find_or_load(prompts, formation_paths, search, config, fleet_path, console)
    names = list(prompts) or [f.prompt for f in formations]
    mission_dir = new_mission_dir(missions, " ".join(names))
    saved = [str(path) for path in save_formations(formations, mission_dir)]
    if dry_run:
        plan = plan_for(config, formations)
        files = write_outputs(plan, mission_dir)
        console.print(f"dry run: plan {plan.duration:.0f} s for {int(plan.active.sum())} vehicles, "
                      f"nothing connected; {', '.join(str(p) for p in files.values())}")
        return MissionResult(mission_dir, "planned", EXIT_OK)
    meta = {"command": "fly", "prompt": " > ".join(names), "prompts": names,
            **({"formation": saved[0]} if len(saved) == 1 else {"formations": saved}),
            "policy": options.policy.value, "rate_hz": options.rate_hz}
    result = run_flight(config, fleet_path, text, lambda start: plan_for(config, formations, start), mission_dir,
                        options, meta, console, live, view, show=ShowReform(config, formations))
    print_result(result, config, console)
    return result


def refly_record(record_path: Path, fleet_path: Path, *, missions: Path, options: FlightOptions, live: bool,
                 console: Console, view: ViewAt | None = None) -> MissionResult:
    """`clipswarm-gcs replay --fly`: fly a completed mission's setpoints again on a fleet."""
    from clipswarm_gcs.mission.refly import recorded_plan, rehomed

    rec = MissionRecord.load(record_path)
    recorded = recorded_plan(rec)
    config, text = read_fleet(fleet_path)
    missing = sorted(set(recorded.sysids) - set(config.sysids))
    if missing:
        raise UserError(f"the record flew sysids {missing}, which {fleet_path} does not list")

    def make_plan(start: StartState) -> Plan:
        return rehomed(recorded, dict(zip(start.sysids, start.origins)), options.home_tolerance_m)

    mission_dir = new_mission_dir(missions, f"refly-{rec.path.parent.name}")
    meta = {"command": "replay --fly", "replay_of": str(rec.path), "policy": options.policy.value,
            "rate_hz": options.rate_hz}
    result = run_flight(config, fleet_path, text, make_plan, mission_dir, options, meta, console, live, view)
    print_result(result, config, console)
    return result
