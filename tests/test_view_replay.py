"""The view over a mission record: its frames, its server, and the page in a real browser.

The record is a real PX4 SITL flight (tests/data/px4-sitl/diamond-5: 5 SIH vehicles)."""

from __future__ import annotations

import io
import json
import math
import signal
import socket
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from clipswarm_gcs.colour import NEUTRAL
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.mission.analysis import flown_positions
from clipswarm_gcs.mission.record import MissionRecord
from clipswarm_gcs.planning.types import Plan
from clipswarm_gcs.view.scene import record_frames
from rich.console import Console

from clipswarm_gcs.view.server import RecordSource, ViewServer, serve_record
from fly_support import cli
from view_support import Running, browser_page, needs_browser

RECORD = Path(__file__).parent / "data" / "px4-sitl" / "diamond-5" / "record.jsonl.gz"


@pytest.fixture(scope="module")
def rec() -> MissionRecord:
    return MissionRecord.load(RECORD)


def test_record_frames_carry_the_flown_positions_and_the_plan_progress(rec):
    frames = record_frames(rec)
    plan = Plan.from_dict(rec.plan)
    times, pos = flown_positions(rec, plan, 10.0)
    assert frames["sysids"] == plan.sysids and len(frames["t"]) == len(times)
    got = np.array([[p if p is not None else [math.nan] * 3 for p in row] for row in frames["p"]], float)
    assert np.nanmax(np.abs(got - pos)) <= 0.006  # rounded to cm
    assert np.isfinite(got).all(axis=-1).mean() > 0.9
    progress = np.asarray(frames["progress"])
    assert progress[0] == 0.0 and progress.max() > 0.99 and (np.diff(progress) >= 0).all()
    hold = next(p for p in plan.phases if p.name == "hold")
    lit = [frames["light"][i] for i, p in enumerate(frames["phase"]) if frames["phases"][p] == "hold"]
    assert max(set(lit), key=lit.count) == plan.light_at(hold.t_start + 0.1).hex != NEUTRAL.hex
    assert frames["light"][0] == NEUTRAL.hex  # on the ground: no formation lit
    phases = {frames["phases"][i] for i in frames["phase"]}
    assert {"takeoff", "hold", "landing"} <= phases
    # While following the plan, each setpoint is near the vehicle (PX4 tracks within metres).
    err = np.array([[math.nan if e is None else e for e in row] for row in frames["err"]], float)
    assert 0 < np.nanmedian(err) < 2.0
    assert all(m in ("OFFBOARD", "HOLD", "LAND", "TAKEOFF", "UNKNOWN", "RETURN", "POSCTL", "MANUAL")
               for row in frames["mode"] for m in row)


def _get(url: str) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as err:
        return err.code, b""


def test_server_is_read_only_on_loopback_and_serves_every_asset_itself(rec):
    with ViewServer(RecordSource(rec), port=0) as server:
        assert server.url.startswith("http://127.0.0.1:")
        status, page = _get(server.url)
        assert status == 200 and b"view.js" in page and b"sky.js" in page
        assert b"http" not in page  # no CDN: every asset from this server
        for asset in ("view.js", "view.css", "sky.js"):
            status, body = _get(server.url + asset)
            assert status == 200 and len(body) > 1000, asset
        assert _get(server.url + "../pyproject.toml")[0] == 404
        assert _get(server.url + "api/live")[0] == 404  # a replay has no live feed
        scene = json.loads(_get(server.url + "api/scene")[1])
        assert scene["mode"] == "replay" and len(scene["scene"]["vehicles"]) == 5
        req = urllib.request.Request(server.url + "api/scene", data=b"{}", method="POST")
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(req, timeout=10)
        assert refused.value.code == 405


def test_a_busy_port_is_one_clear_line(rec):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        with pytest.raises(UserError, match="pick another --view-port"):
            ViewServer(RecordSource(rec), port=taken.getsockname()[1]).start()


@needs_browser
def test_replay_page_plays_and_scrubs_the_record_in_chromium(rec, tmp_path):
    plan = Plan.from_dict(rec.plan)
    times, pos = flown_positions(rec, plan, 10.0)
    with Running(cli("replay", str(RECORD), "--view", "--view-port", "0")) as run:
        url = run.url()
        with browser_page() as page:
            page.goto(url)
            page.wait_for_function("window.viewState.drawn > 0", timeout=30_000)
            assert page.inner_text("#mode") == "replay"
            k = len(times) // 2
            page.evaluate(f"window.viewReplay.seek({times[k]})")
            page.wait_for_function(f"Math.abs(window.viewState.t - {times[k]:.2f}) < 0.06", timeout=10_000)
            state = page.evaluate("window.viewState")
            assert state["count"] == 5 and page.inner_text("#count") == "5"
            assert state["phase"] == page.inner_text("#phase") and state["phase"] in ("hold", "transit", "approach")
            shown = np.array([v["p"] for v in state["vehicles"]], float)
            assert np.abs(shown - pos[k]).max() < 0.02
            assert len(page.query_selector_all("#vehicles tbody tr")) == 5
            page.click("#play")
            page.wait_for_function(f"window.viewState.t > {times[k] + 0.5}", timeout=10_000)
            assert state["drawError"] is None and not page.errors
            page.screenshot(path=str(tmp_path / "replay.png"))
        assert run.finish(interrupt=True) == 0
    assert (tmp_path / "replay.png").stat().st_size > 10_000


@pytest.mark.timeout(60)
def test_replay_view_stops_on_a_ctrl_c_that_the_kernel_hands_to_another_thread():
    """A process-directed SIGINT may land on any thread; the waiting main thread must still see it."""
    out = io.StringIO()

    def interrupt_from_here() -> None:
        while "view: http" not in out.getvalue():  # the server is up and the main thread waits
            time.sleep(0.05)
        signal.pthread_kill(threading.get_ident(), signal.SIGINT)  # this thread takes the signal, not main

    threading.Thread(target=interrupt_from_here, daemon=True).start()
    started = time.monotonic()
    serve_record(RECORD, "127.0.0.1", 0, Console(file=out))
    assert time.monotonic() - started < 20
