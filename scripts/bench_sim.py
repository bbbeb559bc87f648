"""How many fake PX4 vehicles one process flies with correct telemetry rates under 20 Hz setpoints.

The fleet runs alone in a child process (the one being measured); this process
plays the ground station: it streams a moving SET_POSITION_TARGET_LOCAL_NED to
every vehicle at 20 Hz, puts them in offboard and arms them (so they fly), and
counts the telemetry that comes back per vehicle and message. A fleet size
passes while every vehicle gets at least 90% of PX4's nominal rate of every
stream of 5 Hz or more, and the fleet as a whole at least 90% of every stream.

    .venv/bin/python scripts/bench_sim.py                     # one port per vehicle
    .venv/bin/python scripts/bench_sim.py --single-port       # all on one port
    .venv/bin/python scripts/bench_sim.py --counts 50,100,200 --seconds 8
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import selectors
import socket
import time
from collections import Counter
from dataclasses import dataclass

from rich.console import Console
from rich.table import Table

PASS_RATIO = 0.9
PER_VEHICLE_MIN_HZ = 5.0  # slower streams are judged over the whole fleet only (too few samples each)
SETPOINT_HZ = 20.0


def run_fleet(gcs_ports: list[int], conn) -> None:
    """Child process: fly the fleet until told to stop, then report what it cost."""
    from clipswarm_gcs.sitl.fake.fleet import FakeFleet, VehicleSpec

    specs = [VehicleSpec(sysid=i + 1, gcs_port=port, home_offset_m=(3.0 * (i // 20), 3.0 * (i % 20)),
                         params={"COM_DISARM_PRFLT": 600.0}) for i, port in enumerate(gcs_ports)]
    fleet = FakeFleet(specs)
    fleet.start()
    conn.send({e.sysid: e.bind for e in fleet.endpoints})
    conn.recv()  # measurement window starts
    cpu1, wall1, ticks1, late1 = time.process_time(), time.monotonic(), fleet.stats.ticks, fleet.stats.late_ticks
    setpoints1 = sum(v.counters.setpoints for v in fleet.vehicles.values())
    conn.recv()  # ... and ends
    cpu2, wall2 = time.process_time(), time.monotonic()
    report = {
        "cpu": (cpu2 - cpu1) / (wall2 - wall1),
        "late_ticks": fleet.stats.late_ticks - late1,
        "ticks": fleet.stats.ticks - ticks1,
        "setpoints": sum(v.counters.setpoints for v in fleet.vehicles.values()) - setpoints1,
        "armed": sum(v.commander.armed for v in fleet.vehicles.values()),
        "errors": fleet.stats.errors,
    }
    fleet.stop()
    conn.send(report)


@dataclass
class Result:
    count: int
    cpu: float
    worst_vehicle_ratio: float
    worst_stream: str
    fleet_ratios: dict[str, float]
    setpoint_ratio: float
    armed: int
    late_ticks: int
    ticks: int

    @property
    def passed(self) -> bool:
        return self.worst_vehicle_ratio >= PASS_RATIO and min(self.fleet_ratios.values()) >= PASS_RATIO


def measure(count: int, single_port: bool, warmup: float, seconds: float) -> Result:
    from pymavlink.dialects.v20 import common as mavlink

    from clipswarm_gcs.px4 import ONBOARD_STREAM_RATES_HZ, MainMode

    names = {getattr(mavlink, f"MAVLINK_MSG_ID_{n}"): n for n in ONBOARD_STREAM_RATES_HZ}
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(1 if single_port else count)]
    sel = selectors.DefaultSelector()
    for s in socks:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ)
    ports = [socks[0 if single_port else i].getsockname()[1] for i in range(count)]
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=run_fleet, args=(ports, child), daemon=True)
    proc.start()
    try:
        binds = parent.recv()
        gcs = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        out = {sysid: socks[0 if single_port else sysid - 1] for sysid in binds}
        counts: Counter[tuple[int, int]] = Counter()
        armed: set[int] = set()
        start = time.monotonic()
        window = (start + warmup, start + warmup + seconds)
        next_setpoint = next_heartbeat = start
        next_command = start + 1.0
        sent_setpoints = 0
        measuring = False
        while (now := time.monotonic()) < window[1]:
            if not measuring and now >= window[0]:
                measuring = True
                parent.send("start")
                counts.clear()
                sent_setpoints = 0
            if now >= next_setpoint:
                t = now - start
                for sysid, addr in binds.items():
                    angle = 0.3 * t + sysid
                    sp = gcs.set_position_target_local_ned_encode(
                        0, sysid, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x9F8,
                        2.0 * math.cos(angle), 2.0 * math.sin(angle), -3.0, 0, 0, 0, 0, 0, 0, 0, 0)
                    out[sysid].sendto(sp.pack(gcs), addr)
                sent_setpoints += len(binds)
                next_setpoint += 1.0 / SETPOINT_HZ
            if now >= next_heartbeat:
                for sysid, addr in binds.items():
                    out[sysid].sendto(gcs.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs), addr)
                next_heartbeat += 1.0
            if now >= next_command:  # offboard and arm whoever is not flying yet
                for sysid, addr in binds.items():
                    if sysid not in armed:
                        for msg in (gcs.command_long_encode(sysid, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1,
                                                            MainMode.OFFBOARD, 0, 0, 0, 0, 0),
                                    gcs.command_long_encode(sysid, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                                            0, 0, 0, 0, 0, 0)):
                            out[sysid].sendto(msg.pack(gcs), addr)
                next_command += 1.0
            for key, _ in sel.select(max(0.0, min(next_setpoint, next_heartbeat) - time.monotonic())):
                sock = key.fileobj
                while True:
                    try:
                        data = sock.recv(65535)
                    except BlockingIOError:
                        break
                    at = 0
                    while at + 12 <= len(data) and data[at] == 0xFD:  # several messages per datagram
                        msg_id = data[at + 7] | data[at + 8] << 8 | data[at + 9] << 16
                        counts[(data[at + 5], msg_id)] += 1
                        if msg_id == 0 and data[at + 16] & 128:  # HEARTBEAT with the armed flag
                            armed.add(data[at + 5])
                        at += 12 + data[at + 1] + (13 if data[at + 2] & 1 else 0)
        parent.send("stop")
        report = parent.recv()
        proc.join(10)
    finally:
        if proc.is_alive():
            proc.kill()
        for s in socks:
            sel.unregister(s)
            s.close()
    worst, worst_stream, fleet_ratios = math.inf, "", {}
    for msg_id, name in names.items():
        nominal = ONBOARD_STREAM_RATES_HZ[name] * seconds
        per_vehicle = [counts[(sysid, msg_id)] / nominal for sysid in binds]
        fleet_ratios[name] = sum(per_vehicle) / len(per_vehicle)
        if ONBOARD_STREAM_RATES_HZ[name] >= PER_VEHICLE_MIN_HZ and min(per_vehicle) < worst:
            worst, worst_stream = min(per_vehicle), name
    return Result(count, report["cpu"], worst, worst_stream, fleet_ratios,
                  report["setpoints"] / max(1, sent_setpoints), report["armed"], report["late_ticks"], report["ticks"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--counts", default="25,50,100,150,200,250,300,400",
                    help="fleet sizes to try, in order (stops after the first two failures)")
    ap.add_argument("--single-port", action="store_true", help="all vehicles on one port (one shared socket)")
    ap.add_argument("--warmup", type=float, default=3.0, help="seconds before measuring (arming, takeoff)")
    ap.add_argument("--seconds", type=float, default=6.0, help="seconds measured per fleet size")
    args = ap.parse_args()
    console = Console(width=max(Console().width, 150))
    table = Table(title=f"fake fleet, one process, {'one port' if args.single_port else 'one port per vehicle'}, "
                        f"setpoints {SETPOINT_HZ:.0f} Hz, {os.cpu_count()} CPUs")
    for column in ("vehicles", "fleet CPU", "CPU ms per vehicle-s", "worst vehicle", "GPI 50", "LPN 30",
                   "ATT_Q 50", "HB 1", "setpoints used", "armed", "late ticks", "pass"):
        table.add_column(column, justify="right")
    failures, last_pass = 0, None
    for count in (int(c) for c in args.counts.split(",")):
        r = measure(count, args.single_port, args.warmup, args.seconds)
        table.add_row(str(count), f"{r.cpu:.0%}", f"{r.cpu / count * 1000:.1f}", f"{r.worst_vehicle_ratio:.0%}",
                      *(f"{r.fleet_ratios[n]:.0%}" for n in ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED",
                                                            "ATTITUDE_QUATERNION", "HEARTBEAT")),
                      f"{r.setpoint_ratio:.0%}", f"{r.armed}/{count}", f"{r.late_ticks}/{r.ticks}",
                      "yes" if r.passed else "NO")
        console.print(f"{count} vehicles: worst {r.worst_vehicle_ratio:.2f} ({r.worst_stream}), "
                      f"cpu {r.cpu:.0%}, {'pass' if r.passed else 'FAIL'}")
        if r.passed:
            last_pass = count
        else:
            failures += 1
            if failures == 2:
                break
    console.print(table)
    console.print(f"largest fleet with every rate >= {PASS_RATIO:.0%} of nominal: {last_pass} "
                  f"(load average at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())})")


if __name__ == "__main__":
    main()
