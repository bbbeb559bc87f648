"""The mission record: what was planned, what was sent and what came back, as it happened.

A record is one append-only JSON-lines file. The first lines carry the header, the
fleet file and the plan; then come chunks of setpoints and telemetry samples and
single event lines; the last line (if the run ended cleanly) is `end`. Rows are
buffered in memory and written as one chunk line per kind at least every
`flush_interval` seconds by a background thread, then fsync'ed, so a crash or a
power cut loses at most the last second. The reader drops a truncated last line
and says so.

Line kinds (`k`):
    header  format, version, created (unix s), t0_unix, meta
    fleet   path, text (the fleet file as written), config (validated, as a dict)
    plan    plan (the planner's JSON dict)
    replan  t, plan: a plan flown from then on instead (the show re-formed after drop-outs; the
            `reformed` event beside it says who dropped, from which plan time, and how long it took)
    sp      rows [t, sysid, plan_t, n, e, d, vn, ve, vd, an, ae, ad]: setpoints sent (local NED,
            m, m/s, m/s^2; plan_t null while a vehicle holds a fixed point; records made before
            acceleration feed-forward have no an, ae, ad)
    tm      f (field), rows [t, sysid, *values]: telemetry samples received
    event   t, what, sysid (or null), detail
    end     t, outcome, summary
Times `t` are seconds since the record was opened (monotonic clock). Floats keep the decimals
`DECIMALS` gives each value: 1e-7 degrees, millimetres, 0.1 ms.
"""

from __future__ import annotations

import gzip
import json
import math
import os
import threading
import time
import zlib
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet.events import GROUND_PHASES, FlightSink

FORMAT = "clipswarm-gcs/mission"
VERSION = 1
RECORD_NAME = "record.jsonl"

TELEMETRY_FIELDS: dict[str, tuple[str, ...]] = {
    "ned": ("n", "e", "d", "vn", "ve", "vd"),
    "gps": ("lat_deg", "lon_deg", "abs_alt_m", "rel_alt_m"),
    "battery": ("percent", "voltage_v"),
    "mode": ("mode",),
    "armed": ("armed",),
    "landed": ("landed",),
    "health": ("local_ok", "global_ok", "home_ok", "armable"),
    "link": ("connected",),
}
"""Telemetry fields and the names of their values, in row order after (t, sysid)."""

TOLD_EVENTS = ("fault", "policy", "link_lost", "link_back", "homeward", "land_delayed", "policy_land",
               "command_failed", "refused", "interrupted", "touchdown", "past_allowance", "takeoff_again",
               "dropped", "reformed", "sink_failed", "task_failed")
"""Events the live run told people of, which a replay (its text and its view) tells again."""

SETPOINT_COLUMNS = ("t", "plan_t", "n", "e", "d", "vn", "ve", "vd", "an", "ae", "ad")
"""The float columns of a setpoint row, in row order (sysid comes second, after t)."""

DECIMALS: dict[str, int] = {
    "t": 4, "plan_t": 4,  # s: 0.1 ms
    "n": 3, "e": 3, "d": 3, "vn": 3, "ve": 3, "vd": 3, "abs_alt_m": 3, "rel_alt_m": 3,  # m, m/s: 1 mm
    "an": 3, "ae": 3, "ad": 3,  # m/s^2
    "lat_deg": 7, "lon_deg": 7,  # degrees: 1e-7, PX4's own resolution (about 1 cm)
    "percent": 1, "voltage_v": 3,
}
"""Decimals each recorded float keeps, by value name (setpoint columns, TELEMETRY_FIELDS values):
fine enough for what PX4 resolves, short enough to keep lines small. Values not named here
(modes, flags) are stored as they come."""


def _round_sample(name: str, row: tuple[Any, ...]) -> list[Any]:
    """A telemetry row [t, sysid, *values] rounded as DECIMALS says."""
    t, sysid, *values = row
    return [round(t, DECIMALS["t"]), sysid,
            *(round(v, DECIMALS[n]) if isinstance(v, float) and n in DECIMALS else v
              for v, n in zip(values, TELEMETRY_FIELDS[name]))]


class MissionWriter(FlightSink):
    """Appends a mission record; a sink of the flight feed, safe to call from the event loop and from
    MAVSDK's threads. Critical: a flight that cannot be recorded is not flown on."""

    critical = True

    def __init__(
        self,
        path: str | Path,
        *,
        meta: dict[str, Any] | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        flush_interval: float = 0.5,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._clock = clock
        self._t0 = clock()
        self._file = self.path.open("x", encoding="utf-8")
        self._lock = threading.Lock()
        self._flush_lock = threading.Lock()  # one flush at a time, so chunks keep their order
        self._setpoints: list[list[Any]] = []
        self._samples: dict[str, list[list[Any]]] = defaultdict(list)
        self._phase: str | None = None
        self._closed = False
        self._error: Exception | None = None  # the background flush's failure, raised at the next call
        now = wall_clock()
        self._write_now({"k": "header", "format": FORMAT, "version": VERSION, "created": now,
                         "t0_unix": now, "meta": meta or {}})
        self._flush_interval = flush_interval
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="mission-flush", daemon=True)
        self._flusher.start()

    def now(self) -> float:
        """Seconds since the record was opened, on the record's clock."""
        return self._clock() - self._t0

    # --- what gets recorded -------------------------------------------------------
    def fleet(self, path: str | Path | None, text: str, config: dict[str, Any]) -> None:
        self._write_now({"k": "fleet", "path": str(path) if path else None, "text": text, "config": config})

    def plan(self, plan: dict[str, Any]) -> None:
        self._write_now({"k": "plan", "plan": plan})

    def replan(self, plan: dict[str, Any]) -> None:
        self._write_now({"k": "replan", "t": round(self.now(), DECIMALS["t"]), "plan": plan})

    def event(self, what: str, sysid: int | None = None, **detail: Any) -> None:
        """A state change or a decision: written and flushed at once (events are rare)."""
        self._write_now({"k": "event", "t": round(self.now(), DECIMALS["t"]), "what": what, "sysid": sysid,
                         "detail": detail})

    def setpoints(self, t: Sequence[float], sysids: Sequence[int], plan_t: Sequence[float],
                  ned: Sequence[Sequence[float]], vel: Sequence[Sequence[float]],
                  acc: Sequence[Sequence[float]]) -> None:
        """One tick of the setpoint stream: k vehicles' send times, plan time, NED position, velocity, acceleration.

        Stored as given and turned into rows at flush time, off the stream's critical path."""
        self._raise_flush_error()
        with self._lock:
            self._setpoints.append((t, sysids, plan_t, ned, vel, acc))

    def sample(self, name: str, sysid: int, *values: Any, t: float | None = None) -> None:
        """One telemetry sample of field `name` (see TELEMETRY_FIELDS), stamped now unless given."""
        if len(values) != len(TELEMETRY_FIELDS[name]):
            raise ValueError(f"telemetry field {name!r} has values {TELEMETRY_FIELDS[name]}, got {values!r}")
        row = (self.now() if t is None else t, sysid, *values)
        with self._lock:
            self._samples[name].append(row)

    def phase(self, name: str, progress: float) -> None:
        """A `phase` event when the flight's phase changes (progress is the screen's, not recorded)."""
        if name != self._phase and name not in GROUND_PHASES:
            self._phase = name
            self.event("phase", phase=name)

    # --- writing ----------------------------------------------------------------------
    def flush(self) -> None:
        """Write the buffered rows as chunk lines and push them to the disk."""
        with self._flush_lock:
            self._flush()

    def _flush(self) -> None:
        with self._lock:
            if self._closed:
                return
            ticks, self._setpoints = self._setpoints, []
            samples, self._samples = self._samples, defaultdict(list)
        lines = []
        if ticks:
            lines.append(json.dumps({"k": "sp", "rows": _setpoint_rows(ticks)}, separators=(",", ":")))
        for name, rows in samples.items():
            if rows:
                lines.append(json.dumps({"k": "tm", "f": name, "rows": [_round_sample(name, r) for r in rows]},
                                        separators=(",", ":")))
        with self._lock:
            if self._closed:
                return
            if lines:
                self._file.write("\n".join(lines) + "\n")
            self._file.flush()
            os.fsync(self._file.fileno())

    def close(self, outcome: str, **summary: Any) -> None:
        """Flush what is buffered, write the `end` line, close. Idempotent."""
        if self._closed:
            return
        self._stop.set()
        self._flusher.join()
        if self._error is None:  # a record that could not be written ends where it broke
            self.flush()
            self._write_now({"k": "end", "t": round(self.now(), DECIMALS["t"]), "outcome": outcome,
                             "summary": summary})
        with self._lock:
            self._closed = True
            self._file.close()

    def _raise_flush_error(self) -> None:
        """The background flush failed (a full disk, a lost mount): the feed hears it at its next call."""
        if self._error is not None:
            raise OSError(f"the mission record {self.path} cannot be written: {self._error}") from self._error

    def _write_now(self, obj: dict[str, Any]) -> None:
        self._raise_flush_error()
        line = json.dumps(obj, separators=(",", ":"), default=_json_default)
        with self._lock:
            if self._closed:
                return
            self._file.write(line + "\n")
            self._file.flush()
            os.fsync(self._file.fileno())

    def _flush_loop(self) -> None:
        while not self._stop.wait(self._flush_interval):
            try:
                self.flush()
            except Exception as err:  # noqa: BLE001 - no thread dies unseen: the next call raises it
                self._error = err
                return

    def __enter__(self) -> "MissionWriter":
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self.close("crashed" if exc_type else "closed", error=repr(exc) if exc else None)


def _setpoint_rows(ticks: list[tuple[Any, ...]]) -> list[list[Any]]:
    """[t, sysid, plan_t, n, e, d, vn, ve, vd, an, ae, ad] rows of buffered ticks (NaN plan time -> null)."""
    t = np.concatenate([np.asarray(k[0], float) for k in ticks])
    sysid = np.concatenate([np.asarray(k[1], int) for k in ticks])
    plan_t = np.concatenate([np.asarray(k[2], float) for k in ticks])
    ned = np.concatenate([np.asarray(k[3], float).reshape(-1, 3) for k in ticks])
    vel = np.concatenate([np.asarray(k[4], float).reshape(-1, 3) for k in ticks])
    acc = np.concatenate([np.asarray(k[5], float).reshape(-1, 3) for k in ticks])
    columns = np.column_stack([t, plan_t, ned, vel, acc])
    values = np.column_stack([np.round(c, DECIMALS[name])
                              for c, name in zip(columns.T, SETPOINT_COLUMNS)]).tolist()
    return [[row[0], sid, None if math.isnan(row[1]) else row[1], *row[2:]]
            for row, sid in zip(values, sysid.tolist())]


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot record a {type(obj).__name__}")


@dataclass
class MissionRecord:
    """A mission record read back: plain arrays per vehicle, ready for replay."""

    path: Path
    header: dict[str, Any]
    fleet: dict[str, Any] | None
    plan: dict[str, Any] | None
    setpoints: dict[int, np.ndarray]  # sysid -> (k, 11): t, plan_t, n, e, d, vn, ve, vd, an, ae, ad (NaN: not sent)
    telemetry: dict[str, dict[int, list[list[Any]]]]  # field -> sysid -> rows [t, *values]
    events: list[dict[str, Any]]
    end: dict[str, Any] | None
    truncated: bool = False  # the last line was cut off (crash, power cut, copy in progress)
    lines: int = 0
    notes: list[str] = field(default_factory=list)
    replans: list[dict[str, Any]] = field(default_factory=list)  # the `replan` lines: t, plan

    @property
    def complete(self) -> bool:
        return self.end is not None and not self.truncated

    @property
    def sysids(self) -> list[int]:
        ids = set(self.setpoints)
        for per_vehicle in self.telemetry.values():
            ids.update(per_vehicle)
        return sorted(ids)

    def track(self, sysid: int) -> np.ndarray:
        """Flown local NED positions of one vehicle: (k, 4) t, n, e, d."""
        rows = self.telemetry.get("ned", {}).get(sysid, [])
        if not rows:
            return np.zeros((0, 4))
        return np.asarray(rows, dtype=float)[:, :4]

    def events_of(self, what: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e["what"] == what]

    @classmethod
    def load(cls, path: str | Path) -> "MissionRecord":
        """Read a record (its file, or the folder holding `record.jsonl`); a cut-off last line is dropped."""
        path = resolve_record(path)
        raw = read_maybe_gzipped(path)
        text_lines = raw.split(b"\n")
        truncated = False
        if text_lines and text_lines[-1] == b"":
            text_lines.pop()
        elif text_lines:
            truncated = True  # no newline at the end: the last line may be partial
        objs: list[dict[str, Any]] = []
        notes: list[str] = []
        for i, line in enumerate(text_lines):
            try:
                obj = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError):
                obj = None
            if isinstance(obj, dict):
                objs.append(obj)
                continue
            if i == 0:
                raise UserError(f"{path} is not a clipswarm-gcs mission record (its first line is no JSON object); "
                                f"give a mission folder or the {RECORD_NAME} a flight wrote")
            if i == len(text_lines) - 1:
                truncated = True
                notes.append(f"line {i + 1} is cut off; read up to line {i}")
                break
            raise UserError(f"mission record {path} is damaged at line {i + 1} (not a JSON object); "
                            "only a cut-off last line can be skipped")
        if truncated and not notes:
            notes.append(f"the file does not end with a newline; read {len(objs)} lines")
        if not objs or objs[0].get("k") != "header" or objs[0].get("format") != FORMAT:
            raise UserError(f"{path} is not a clipswarm-gcs mission record (no header line)")
        if objs[0].get("version") != VERSION:
            raise UserError(f"mission record {path} has version {objs[0].get('version')}, this reader "
                            f"reads version {VERSION}")
        fleet = plan = end = None
        sp_rows: dict[int, list[list[float]]] = defaultdict(list)
        telemetry: dict[str, dict[int, list[list[Any]]]] = defaultdict(lambda: defaultdict(list))
        events: list[dict[str, Any]] = []
        replans: list[dict[str, Any]] = []
        for obj in objs[1:]:
            kind = obj.get("k")
            if kind == "sp":
                for row in obj["rows"]:
                    sp_rows[int(row[1])].append([row[0], *row[2:], *[math.nan] * (len(SETPOINT_COLUMNS) + 1 - len(row))])
            elif kind == "tm":
                for row in obj["rows"]:
                    telemetry[obj["f"]][int(row[1])].append([row[0], *row[2:]])
            elif kind == "event":
                events.append(obj)
            elif kind == "fleet":
                fleet = obj
            elif kind == "plan":
                plan = obj["plan"]
            elif kind == "replan":
                replans.append(obj)
            elif kind == "end":
                end = obj
        setpoints = {sid: np.asarray(rows, dtype=float) for sid, rows in sorted(sp_rows.items())}
        return cls(path=path, header=objs[0], fleet=fleet, plan=plan, setpoints=setpoints,
                   telemetry={f: dict(v) for f, v in telemetry.items()}, events=events, end=end,
                   truncated=truncated, lines=len(objs), notes=notes, replans=replans)


def read_maybe_gzipped(path: Path) -> bytes:
    """A file's bytes, decompressed when its name ends in .gz (archived records and data). A .gz cut
    short gives what it holds up to the cut, as a cut plain file does; one that cannot be read or is
    no gzip at all is a `UserError`."""
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise UserError(f"cannot read {path}: {err.strerror}") from None
    if path.suffix != ".gz":
        return raw
    try:
        return gzip.decompress(raw)
    except EOFError:  # cut short (copied while being written, a broken download): keep what is there
        return zlib.decompressobj(wbits=zlib.MAX_WBITS | 16).decompress(raw)
    except (gzip.BadGzipFile, zlib.error) as err:
        raise UserError(f"{path} cannot be read as gzip ({err}); a plain file must not end in .gz: "
                        "rename it, or copy it again if it is a broken archive") from None


def resolve_record(path: str | Path) -> Path:
    """A record is named by its file or by its mission folder (which may hold it gzipped, as archives do)."""
    path = Path(path)
    if path.is_dir():
        plain = path / RECORD_NAME
        path = plain if plain.is_file() or not (path / f"{RECORD_NAME}.gz").is_file() else path / f"{RECORD_NAME}.gz"
    if not path.is_file():
        raise UserError(f"no mission record at {path}; give a folder under missions/ or its {RECORD_NAME}")
    return path


def new_mission_dir(root: str | Path, slug: str, wall_clock: Callable[[], float] = time.time) -> Path:
    """A fresh folder `root/<UTC time>-<slug>` for one mission (never reuses an existing one)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(wall_clock()))
    clean = "".join(c if c.isalnum() else "-" for c in slug.lower()).strip("-")[:40] or "mission"
    root = Path(root)
    for n in range(1000):
        candidate = root / (f"{stamp}-{clean}" if n == 0 else f"{stamp}-{clean}-{n}")
        try:
            candidate.mkdir(parents=True)
            return candidate
        except FileExistsError:
            continue
    raise UserError(f"could not make a new mission folder under {root}")
