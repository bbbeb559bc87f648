"""Benchmark: one ground-station process flying 10, 50 and 100 fake vehicles at 20 Hz.

For each fleet size the fake PX4 fleet runs in a second process (its own CPU), the
ground station in this one: connect, preflight, plan from the vehicles' positions
(a grid formation in a vertical plane), arm, take off, offboard through a long
hold, land. From the mission record it reports, per vehicle, the setpoint rate
achieved while streaming and the gaps between two setpoints of one vehicle (99th
percentile and worst); the CPU use of this process (all its threads, MAVSDK's
included) and of the fake fleet's, over the streaming window.

    .venv/bin/python scripts/bench_fleet.py              # 10, 50, 100 vehicles
    .venv/bin/python scripts/bench_fleet.py --sizes 100 --hold 30

    .venv/bin/python scripts/bench_fleet.py --view       # the same, a headless Chromium watching

With `--view` each flight serves its live view (`fly --view`) and a headless Chromium keeps
the page open throughout: the table then also gives the page's drawn frames per second while
streaming, and the gaps show what watching costs the fleet (compare with a run without it).
`--screenshot PATH` saves the page in the middle of the last size's hold.

Target: 100 vehicles at 20 Hz with the 99th percentile gap under 100 ms.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml
from rich.console import Console
from rich.table import Table

from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs.fleet.manager import FlightOptions
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.mission.record import MissionRecord, new_mission_dir
from clipswarm_gcs.pipeline import load_fleet, plan_for, run_flight
from clipswarm_gcs.sitl.section import sitl_fleet_config

FAST_PX4 = {"MPC_TKO_SPEED": 3.0, "MPC_Z_VEL_MAX_DN": 3.0, "MPC_LAND_SPEED": 2.0, "MPC_LAND_ALT2": 2.0,
            "COM_DISARM_LAND": 1.0}
ORIGIN = {"lat": 47.397742, "lon": 8.545594, "alt": 488.0}


def serve(fleet_file: str) -> None:
    """Child process: run the fake fleet of a fleet file until SIGTERM."""
    from clipswarm_gcs.sitl.fake.fleet import serve as serve_fleet
    from clipswarm_gcs.sitl.launch import fake_fleet

    serve_fleet(fake_fleet(load_fleet(fleet_file)), lambda _: print("ready", flush=True))


def free_port_base(span: int) -> int:
    """A port base with `span` free UDP ports after it."""
    import socket

    for base in range(31000, 60000, 100):
        socks = []
        try:
            for p in range(base, base + span):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free UDP port range")


def fleet_files(n: int, hold: float, folder: Path) -> tuple[Path, Path]:
    """(fleet file with the fake `sitl:` section for the fake's process, the same without it for the GCS)."""
    cols = math.ceil(math.sqrt(n))
    size = max(8.0, 3.5 * (cols - 1))
    data = {"version": 1,
            "sitl": {"kind": "fake", "count": n, "port_base": free_port_base(10), "spacing": 5.0, "params": FAST_PX4},
            "show": {"origin": ORIGIN, "plane": "vertical", "center": [0, 5.0 * cols / 2 + 10], "altitude": size / 2 + 5,
                     "size": size, "hold": hold, "layer_spacing": 4},
            "limits": {"min_separation": 3, "tracking_allowance": 0.0, "max_speed_xy": 5, "max_speed_up": 3,
                       "max_speed_down": 3, "max_acceleration": 3, "max_altitude": 120}}  # a 3.5 m grid: no allowance
    config = sitl_fleet_config(data)
    with_sitl = folder / "fleet-fake.yaml"
    with_sitl.write_text(yaml.safe_dump(data, sort_keys=False))
    gcs = config.to_dict()
    gcs.pop("sitl")
    without = folder / "fleet.yaml"
    without.write_text(yaml.safe_dump(gcs, sort_keys=False))
    return with_sitl, without


def grid_formation(n: int) -> Formation:
    cols = math.ceil(math.sqrt(n))
    k = np.arange(n)
    pts = np.stack([k % cols, k // cols], axis=1) * (80.0 / max(cols - 1, 1)) + 10.0
    return Formation(positions=pts.astype(float), prompt=f"a grid of {n}", score=1.0, scorer="bench")


class Watcher(threading.Thread):
    """A headless Chromium on the live view for the whole flight: (wall time, frames drawn) each second."""

    def __init__(self, url: str, screenshot: Path | None, at_s: float) -> None:
        super().__init__(daemon=True)
        self.url, self.screenshot, self.at_s = url, screenshot, at_s
        self.samples: list[tuple[float, int]] = []
        self.error = ""

    def run(self) -> None:
        import shutil

        from playwright.sync_api import sync_playwright

        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=shutil.which("chromium"),
                                            args=["--no-sandbox"])
                page = browser.new_page(viewport={"width": 1400, "height": 800})
                deadline = time.time() + 60
                while True:  # the server starts once the fake fleet is up
                    try:
                        page.goto(self.url)
                        break
                    except Exception:
                        if time.time() > deadline:
                            raise
                        time.sleep(0.5)
                page.wait_for_function("window.viewState.connected", timeout=60_000)
                start = time.time()
                while page.evaluate("window.viewState.connected"):
                    self.samples.append((time.time(), page.evaluate("window.viewState.drawn")))
                    if self.screenshot and time.time() - start > self.at_s:
                        page.screenshot(path=str(self.screenshot))
                        self.screenshot = None
                    time.sleep(1.0)
                browser.close()
        except Exception as err:  # reported in the table; the flight goes on without a watcher
            self.error = str(err).splitlines()[0]

    def fps(self, t0: float, t1: float) -> float:
        s = np.array([x for x in self.samples if t0 <= x[0] <= t1], float)
        return float((s[-1, 1] - s[0, 1]) / (s[-1, 0] - s[0, 0])) if len(s) > 1 else math.nan


def free_tcp_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class CpuSampler(threading.Thread):
    """(wall time, this process's CPU seconds, the other process's CPU seconds) every 0.2 s."""

    def __init__(self, other_pid: int) -> None:
        super().__init__(daemon=True)
        self.other = other_pid
        self.samples: list[tuple[float, float, float]] = []
        self.stop = threading.Event()
        self.tick = os.sysconf("SC_CLK_TCK")

    def other_cpu(self) -> float:
        fields = Path(f"/proc/{self.other}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / self.tick

    def run(self) -> None:
        while not self.stop.is_set():
            self.samples.append((time.time(), time.process_time(), self.other_cpu()))
            self.stop.wait(0.2)

    def usage(self, t0: float, t1: float) -> tuple[float, float]:
        s = np.array([x for x in self.samples if t0 <= x[0] <= t1])
        if len(s) < 2:
            return math.nan, math.nan
        wall = s[-1, 0] - s[0, 0]
        return (s[-1, 1] - s[0, 1]) / wall * 100, (s[-1, 2] - s[0, 2]) / wall * 100


def bench(n: int, hold: float, rate: float, folder: Path, view: bool = False,
          screenshot: Path | None = None) -> dict[str, float]:
    with_sitl, fleet_path = fleet_files(n, hold, folder)
    fake = subprocess.Popen([sys.executable, __file__, "--serve", str(with_sitl)], stdout=subprocess.PIPE, text=True)
    try:
        assert fake.stdout is not None and fake.stdout.readline().strip() == "ready"
        config = FleetConfig.from_dict(yaml.safe_load(fleet_path.read_text()))
        formation = grid_formation(n)
        sampler = CpuSampler(fake.pid)
        sampler.start()
        mission = new_mission_dir(folder / "missions", f"bench-{n}")
        quiet = Console(file=io.StringIO())
        port = free_tcp_port()
        watcher = Watcher(f"http://127.0.0.1:{port}/", screenshot, at_s=hold / 2 + 25) if view else None
        if watcher is not None:
            watcher.start()
        result = run_flight(config, fleet_path, fleet_path.read_text(), lambda s: plan_for(config, [formation], s),
                            mission, FlightOptions(rate_hz=rate, connect_timeout_s=30, preflight_timeout_s=30),
                            {"command": "bench", "vehicles": n}, quiet, live=False,
                            view=("127.0.0.1", port) if view else None)
        sampler.stop.set()
        sampler.join()
        if watcher is not None:
            watcher.join(timeout=30)
    finally:
        fake.send_signal(signal.SIGTERM)
        fake.wait(timeout=30)
    rec = MissionRecord.load(mission)
    streaming = [sp[:, 0] for sp in rec.setpoints.values() if len(sp) > 1]
    t0 = max(t[0] for t in streaming)
    t1 = min(t[-1] for t in streaming)
    rates = [(len(t) - 1) / (t[-1] - t[0]) for t in streaming]
    gaps = np.concatenate([np.diff(t) for t in streaming]) * 1000
    cpu_gcs, cpu_fake = sampler.usage(rec.header["t0_unix"] + t0, rec.header["t0_unix"] + t1)
    unix = rec.header["t0_unix"]
    page_fps = watcher.fps(unix + t0, unix + t1) if watcher is not None else math.nan
    return {"vehicles": n, "view": ("page " + watcher.error) if watcher is not None and watcher.error
            else "page" if watcher is not None else "none", "page_fps": page_fps,
            "outcome": result.outcome, "streamed_s": t1 - t0,
            "rate_min": min(rates), "rate_mean": float(np.mean(rates)),
            "gap_p50_ms": float(np.percentile(gaps, 50)), "gap_p99_ms": float(np.percentile(gaps, 99)),
            "gap_max_ms": float(gaps.max()), "cpu_gcs_pct": cpu_gcs, "cpu_fake_pct": cpu_fake,
            "hold_end_max_m": max((e.hold_end_m for e in result.errors), default=math.nan),
            **{k: v for k, v in rec.end["summary"]["stream"].items() if k.endswith("_ms")}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 100])
    parser.add_argument("--hold", type=float, default=20.0, help="seconds in formation (the steady stretch)")
    parser.add_argument("--rate", type=float, default=20.0)
    parser.add_argument("--json", type=Path, help="also write the rows here")
    parser.add_argument("--keep", type=Path, help="keep fleet files and mission records in this folder")
    parser.add_argument("--view", action="store_true", help="serve the live view, a headless Chromium watching it")
    parser.add_argument("--screenshot", type=Path, help="with --view: the page mid-hold of the last size, as PNG")
    parser.add_argument("--serve", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve:
        serve(args.serve)
        return
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            folder = (args.keep or Path(tmp)) / f"n{n}"
            folder.mkdir(parents=True, exist_ok=True)
            last = n == args.sizes[-1]
            rows.append(bench(n, args.hold, args.rate, folder, args.view, args.screenshot if last else None))
            print(json.dumps(rows[-1]), flush=True)
    table = Table(title=f"one GCS process, {args.rate:g} Hz setpoints, {os.cpu_count()} cores")
    for col in ("vehicles", "view", "page fps", "outcome", "streamed s", "rate/vehicle min (mean) Hz", "gap p50 ms",
                "gap p99 ms", "gap max ms", "GCS CPU %", "fake fleet CPU %", "hold err max m"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(str(r["vehicles"]), r["view"], f"{r['page_fps']:.1f}", r["outcome"], f"{r['streamed_s']:.0f}",
                      f"{r['rate_min']:.2f} ({r['rate_mean']:.2f})", f"{r['gap_p50_ms']:.1f}",
                      f"{r['gap_p99_ms']:.1f}", f"{r['gap_max_ms']:.1f}", f"{r['cpu_gcs_pct']:.0f}",
                      f"{r['cpu_fake_pct']:.0f}", f"{r['hold_end_max_m']:.2f}")
    Console(width=170).print(table)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
