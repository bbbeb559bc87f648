"""The options the commands share, each declared once: the search's (`formation`, `plan`, `fly`) and the
flight's (`fly`, `replay --fly`).

An option is a `Flag` naming the dataclass field it sets (`FindOptions` or `SearchParams` for a search,
`FlightOptions` for a flight), with its flag and help; its default is that field's, read from the
dataclass and never written here. A group's decorator (`with_search`, `with_flight`) adds the group's
options to a typer command's signature, which is what typer builds the command from, and hands the
command one value in their place: the search's `find_formations` keywords, or a checked
`FlightOptions`. A field no flag sets is in its group's `not_on_cli`, with the reason.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import inspect
import math
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Optional, TypeVar, Union

import typer

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet.options import FlightOptions
from clipswarm_gcs.fleet.policy import Policy
from clipswarm_gcs.formation.params import FindOptions, SearchParams

Check = Callable[[str, Any], Any]
"""(flag, value given) -> the value to set; a value out of range is a `UserError`."""
Command = TypeVar("Command", bound=Callable[..., Any])
CONTEXT = "_cli_context"
"""The parameter that brings a command its click context (typer gives one per command), which tells an
option given from one left out."""


@dataclass(frozen=True)
class Flag:
    """One command-line option: the field it sets, its help, and where its flag's word or its shown
    default differ from the field's."""

    field: str
    help: str
    word: str | None = None  # the flag is --WORD; None: the field's name, dashed
    unset: bool = False  # left out, the command gets None ("not given": the search decides); --help shows the field's
    shown: str | None = None  # the default as --help words it, where the field's own value would mislead
    panel: str | None = None  # --help's heading; None: the group's
    check: Check | None = None

    @property
    def param(self) -> str:
        """The command's parameter name."""
        return (self.word or self.field).replace("-", "_")

    @property
    def flag(self) -> str:
        return "--" + self.param.replace("_", "-")


@dataclass(frozen=True)
class OptionGroup:
    """Options a command takes together, built into one value (`build`) from the fields they set."""

    panel: str
    sources: tuple[type, ...]  # the dataclasses whose fields the flags set, and whose defaults they take
    flags: tuple[Flag, ...]
    not_on_cli: Mapping[str, str]  # field -> why no flag sets it
    build: Callable[[dict[str, Any]], Any]  # {field: value given, None if left out and unset} -> the command's value

    def source_field(self, flag: Flag) -> tuple[type, dataclasses.Field]:
        """The dataclass and field a flag sets."""
        for source in self.sources:
            found = {f.name: f for f in dataclasses.fields(source)}
            if flag.field in found:
                return source, found[flag.field]
        raise KeyError(f"{flag.field} is a field of none of {[s.__name__ for s in self.sources]}")

    def default(self, flag: Flag) -> Any:
        """The field's default, as the command line gives it (an enum's value)."""
        default = self.source_field(flag)[1].default
        return default.value if isinstance(default, enum.Enum) else default

    def parameter(self, flag: Flag, panel: str | None = None) -> inspect.Parameter:
        """The typer parameter of one flag: typed as its field, defaulting to the field's default, under its
        own heading in --help, else `panel`, else the group's."""
        source, f = self.source_field(flag)
        kind = _command_line_type(typing.get_type_hints(source)[f.name])
        default = self.default(flag)
        option = typer.Option(flag.flag, help=flag.help, show_default=flag.shown or True,
                              rich_help_panel=flag.panel or panel or self.panel)
        return inspect.Parameter(flag.param, inspect.Parameter.KEYWORD_ONLY, default=default,
                                 annotation=Annotated[Optional[kind] if default is None else kind, option])

    def values(self, given: Mapping[str, Any], ctx: typer.Context) -> dict[str, Any]:
        """field -> value from the command's parameters, each checked; None for an `unset` flag left out."""
        out = {}
        for flag in self.flags:
            value = None if flag.unset and _left_out(ctx, flag.param) else given[flag.param]
            out[flag.field] = flag.check(flag.flag, value) if flag.check and value is not None else value
        return out

    def adds_to(self, into: str, panel: str | None = None) -> Callable[[Command], Command]:
        """A decorator: the command's parameter `into` becomes this group's options (under `panel` in --help,
        else the group's heading), and gets their value."""
        def decorate(command: Command) -> Command:
            own = inspect.signature(command, eval_str=True)
            if into not in own.parameters:
                raise TypeError(f"{command.__name__} has no parameter {into!r} for the {self.panel} options")
            taken = {flag.param for flag in self.flags}
            shared = CONTEXT in own.parameters  # a group added below this one takes the context too

            @functools.wraps(command)
            def run(**given: Any) -> Any:
                ctx: typer.Context = given[CONTEXT] if shared else given.pop(CONTEXT)
                mine = {name: given.pop(name) for name in taken}
                return command(**given, **{into: self.build(self.values(mine, ctx))})

            parameters = [p for name, p in own.parameters.items() if name != into]
            parameters += [self.parameter(flag, panel) for flag in self.flags]
            if not shared:
                parameters.append(inspect.Parameter(CONTEXT, inspect.Parameter.KEYWORD_ONLY, annotation=typer.Context))
            run.__signature__ = own.replace(parameters=parameters)  # type: ignore[attr-defined]
            run.__annotations__ = {p.name: p.annotation for p in parameters}
            return typing.cast(Command, run)

        return decorate


def _left_out(ctx: typer.Context, name: str) -> bool:
    """Whether the user left an option out: its value is click's default, not one given."""
    source = ctx.get_parameter_source(name)
    return source is None or source.name in ("DEFAULT", "DEFAULT_MAP")


def _command_line_type(hint: Any) -> Any:
    """A field's type as the command line parses it: a choice (a Literal or an enum) as the text given,
    which the search or `check` refuses with a line naming the choices; `X | None` as X."""
    if typing.get_origin(hint) in (Union, types.UnionType):
        [hint] = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) is Literal or (isinstance(hint, type) and issubclass(hint, enum.Enum)):
        return str
    return hint


# --- the search ----------------------------------------------------------------------------------

PAPER = "Search, --method paper only (Algorithm 1; Table 1's defaults)"

SEARCH = OptionGroup(
    panel="Search",
    sources=(FindOptions, SearchParams),
    flags=(
        Flag("clip", "Scorer: NAME:TAG (open_clip pretrained, needs the model hub or its cache), "
                     "NAME:/path/to/weights.safetensors|.pt|.bin, or 'iou' (test scorer: IoU with the shape the "
                     "prompt names).", shown="the bundled offline model"),
        Flag("precision", "Scorer precision: fp32, bf16 (autocast: ~4x faster where the CPU has AMX or "
                          "AVX512-BF16, slower where it must emulate it) or auto (bf16 where native)."),
        Flag("device", "cpu or cuda.", shown="cuda when present"),
        Flag("method", "Search method: race (local searches from the best first formations race, the worse half "
                       "dropped every few iterations, each climbing its score's gradient where the scorer has "
                       "one) or paper (CLIPSwarm's Algorithm 1 as published)."),
        Flag("budget", "Evaluations the search may spend; a larger budget continues the same search.",
             shown=f"the method's: race its own, paper population x iterations "
                   f"({SearchParams.population * SearchParams.iterations:,})"),
        Flag("robots", "m, robots in each formation; plan and fly: at most the fleet's vehicles.", unset=True,
             shown=f"{SearchParams.robots}; plan and fly: every vehicle of the fleet"),
        Flag("seed", "Seed of the search's random generator: same seed, same result."),
        Flag("warm_start", "First population: paper (the five predefined shapes and plain random "
                           "modifications), extended (also turned, stretched and dented ones) or none (uniform "
                           "formations only)."),
        Flag("layout", "outline: after the search, re-place the robots along the contour found (corners kept, "
                       "the rest evenly; kept only if the scorer agrees); found: the search's formation as it is."),
        Flag("contour", "Contour drawn through the robots: hull (the paper) or alpha (follows concave outlines).",
             unset=True, shown="per prompt: the hull for a convex shape, alpha otherwise"),
        Flag("drawing", "What the scorer is shown: contour (the paper: contour line and dots) or lights (the dots "
                        "alone with a glow, as the audience sees the show)."),
        Flag("batch_size", "Drawings per scorer call."),
        Flag("population", "n, formations per iteration; best, sampled and random follow it in proportion "
                           "unless given.", unset=True, panel=PAPER),
        Flag("iterations", "it, iterations of the search.", unset=True, panel=PAPER),
        Flag("best", "b, best formations kept.", unset=True, panel=PAPER),
        Flag("sampled", "k, formations drawn in proportion to score.", unset=True, panel=PAPER),
        Flag("interior", "h, interior-move variants per best one.", unset=True, panel=PAPER),
        Flag("random", "r, new random formations per iteration.", unset=True, panel=PAPER),
        Flag("lim", "Largest move per coordinate, in canvas units of 100.", unset=True, panel=PAPER),
    ),
    not_on_cli={"spacing": "plan and fly set it from the fleet file's min_separation and show size "
                           "(planning.geometry.required_spacing); formation has no fleet to space for"},
    build=dict,
)
"""`formation`, `plan` and `fly`: every option of the search; the command gets `find_formations`' keywords."""


def with_search(command: Command) -> Command:
    """The search's options in place of the command's `search` parameter (`find_formations`' keywords)."""
    return SEARCH.adds_to("search")(command)


# --- the flight ----------------------------------------------------------------------------------

def _policy(flag: str, value: str) -> Policy:
    if value == "default":
        raise UserError(f"{flag} default is now called {Policy.STOP.value}; the default is {Policy.REFORM.value}")
    try:
        return Policy(value)
    except ValueError:
        raise UserError(f"unknown {flag} {value!r}; use one of: {', '.join(p.value for p in Policy)}") from None


def _rate(flag: str, value: float) -> float:
    if not 2.0 < value <= 100.0:
        raise UserError(f"{flag} {value:g} Hz must be above PX4's 2 Hz offboard minimum and at most 100 Hz")
    return value


def _above_zero(unit: str) -> Check:
    def check(flag: str, value: float) -> float:
        if not (math.isfinite(value) and value > 0):
            raise UserError(f"{flag} {value:g} {unit} must be a number above 0")
        return value

    return check


def _percentage(flag: str, value: float) -> float:
    if not 0.0 <= value <= 100.0:
        raise UserError(f"{flag} {value:g} must be a percentage, 0..100")
    return value


FLIGHT = OptionGroup(
    panel="Flight",
    sources=(FlightOptions,),
    flags=(
        Flag("policy", "What the fleet does on Ctrl-C, a lost link, a vehicle off its track or a refused command: "
                       "reform (the faulty vehicle lands, the others fly the show re-drawn for them), stop (the faulty "
                       "vehicle lands, the others hold, then land), hold-all, land-all, return-all.",
             check=_policy),
        Flag("rate_hz", "Setpoints per second to every vehicle (PX4 needs more than 2).", word="rate", check=_rate),
        Flag("max_deviation_m", "Metres off its setpoint that make a vehicle faulty.", word="max-deviation",
             check=_above_zero("m")),
        Flag("link_timeout_s", "Seconds without telemetry that make a link lost.", word="link-timeout",
             check=_above_zero("s")),
        Flag("connect_timeout_s", "Seconds to wait for every vehicle of the fleet file.", word="connect-timeout",
             check=_above_zero("s")),
        Flag("preflight_timeout_s", "Seconds to wait for every vehicle to pass preflight.", word="preflight-timeout",
             check=_above_zero("s")),
        Flag("min_battery_pct", "Preflight: lowest battery charge (percent) to take off with.", word="min-battery",
             check=_percentage),
    ),
    not_on_cli={
        "home_tolerance_m": "how far from its fleet-file home a vehicle may boot: the accuracy of PX4's home "
                            "position, a property of the vehicles, not a choice per flight",
        "off_track_grace_s": "how long off its track before a vehicle is faulty: tuned with the manager's "
                             "fault detection against PX4 records, --max-deviation is the choice a user makes",
        "pre_stream_s": "PX4 refuses offboard until setpoints stream: a protocol need, not a choice",
        "takeoff_tolerance_m": "how close to the take-off height counts as up: PX4's take-off accuracy",
        "takeoff_timeout_s": "PX4's take-off time at its default parameters, beyond which it has failed",
        "land_timeout_s": "PX4's landing time at its default parameters, beyond which it has failed",
        "policy_hold_s": "part of what the policies do (the others hold, then land); --policy picks one",
        "arm_tries": "resends of an arm command PX4 did not take: link robustness, not a choice",
        "telemetry_hz": "follows the fleet's size (FlightOptions.rates): 30 Hz up to 20 vehicles, 10 Hz above",
    },
    build=lambda values: FlightOptions(**values),
)
"""`fly` and `replay --fly`: how the manager flies; the command gets a checked `FlightOptions`."""


def with_flight(panel: str | None = None) -> Callable[[Command], Command]:
    """The flight's options in place of the command's `flight` parameter (a checked `FlightOptions`), under
    `panel` in --help (e.g. where they count only with another option), else "Flight"."""
    return FLIGHT.adds_to("flight", panel)
