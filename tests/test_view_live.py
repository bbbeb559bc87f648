"""`fly --view` in a real browser: a headless Chromium watches a fake fleet fly a diamond, and
what the page shows is held against the mission record afterwards."""

from __future__ import annotations

import numpy as np
import pytest

from clipswarm_gcs.colour import SHOW_WHITE
from clipswarm_gcs.mission.analysis import flown_positions
from clipswarm_gcs.planning.types import Plan
from clipswarm_gcs.sitl.fake.fleet import free_udp_ports
from fly_support import cli, diamond_file, only_record, write_fleet
from view_support import Running, browser_page, needs_browser


@needs_browser
@pytest.mark.flight
def test_fly_view_shows_the_fleet_as_it_flies(tmp_path):
    fleet = write_fleet(tmp_path / "fleet.yaml", 5, hold=4.0)
    missions = tmp_path / "missions"
    args = cli("fly", "a diamond", "--fleet", str(fleet), "--formation", str(diamond_file(tmp_path / "f.json")),
               "--missions", str(missions), "--no-live", "--view", "--view-port", "0")
    seen: dict = {}
    with Running(args) as run:
        url = run.url()
        assert url.startswith("http://127.0.0.1:")
        with browser_page() as page:
            page.goto(url)
            page.wait_for_function("window.viewState.connected", timeout=60_000)
            page.wait_for_function("window.viewState.phase === 'hold'", timeout=120_000)
            page.wait_for_timeout(1500)  # into the hold: the vehicles stand still
            seen = page.evaluate("window.viewState")
            seen["phase_text"] = page.inner_text("#phase")
            seen["count_text"] = page.inner_text("#count")
            seen["rows"] = len(page.query_selector_all("#vehicles tbody tr"))
            seen["targets"] = page.evaluate("view.scene.formations[0].targets.length")
            page.screenshot(path=str(tmp_path / "live.png"))
            page.wait_for_function("!window.viewState.connected", timeout=120_000)
            assert page.inner_text("#mode") == "ended" and not page.errors
        assert run.finish() == 0, "".join(run.lines[-20:])
    assert seen["mode"] == "live" and seen["drawError"] is None
    assert seen["count"] == 5 and seen["count_text"] == "5" and seen["rows"] == 5 and seen["targets"] == 5
    assert seen["phase_text"] == "hold" and seen["frames"] >= 10
    assert seen["light"] == SHOW_WHITE.hex  # the formation's light in its hold (a file without a colour: white)
    assert {v["light"] for v in seen["vehicles"]} == {SHOW_WHITE.hex}  # and every vehicle acknowledged it
    rec = only_record(missions)
    times, pos = flown_positions(rec, Plan.from_dict(rec.plan), 50.0)
    k = int(np.argmin(np.abs(times - seen["t"])))
    held = [p["t"] for p in rec.events_of("phase") if p["detail"]["phase"] == "hold"]
    assert held and held[0] <= seen["t"]
    shown = {v["sysid"]: v["p"] for v in seen["vehicles"]}
    flown = dict(zip(Plan.from_dict(rec.plan).sysids, pos[k]))
    assert set(shown) == set(flown)
    for sid, p in shown.items():
        assert np.linalg.norm(np.asarray(p) - flown[sid]) < 0.5, (sid, p, flown[sid])
    assert (tmp_path / "live.png").stat().st_size > 10_000


@needs_browser
def test_sitl_fake_view_shows_the_simulated_vehicles(tmp_path):
    (port,) = free_udp_ports(1)
    with Running(cli("sitl", "fake", "-n", "3", "--single-port", "--port-base", str(port), "--bind-base", "0",
                     "--view", "--view-port", "0")) as run:
        url = run.url()
        with browser_page() as page:
            page.goto(url)
            page.wait_for_function("window.viewState.connected && window.viewState.count === 3", timeout=30_000)
            state = page.evaluate("window.viewState")
            homes = page.evaluate("view.scene.vehicles.map((v) => v.home)")
            assert not page.errors and state["drawError"] is None
        assert run.finish(interrupt=True) == 0
    # On the ground, each vehicle stands on its home of the 7.5 m grid.
    shown = np.array([v["p"] for v in state["vehicles"]], float)
    assert np.abs(shown - np.array(homes, float)).max() < 0.1
    assert sorted({round(abs(a - b), 1) for a in np.array(homes)[:, 0] for b in np.array(homes)[:, 0]})[-1] == 7.5
