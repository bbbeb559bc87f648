"""The fake against real PX4 SITL: every shared setpoint stream replayed through the fake's flight model.

    python scripts/fidelity.py [--data tests/data/px4-sitl] [--seeds 6] [--latency S --tau S --drag 1/S ...]

Prints, per vehicle of each mission record and per run of response.jsonl, PX4's worst tracking
error and, for the fake's mean model and for the fake wandering as PX4 SITL does (expected error
over `--seeds` seeded runs), the fake's worst, the ratio and the RMS difference of the two error
curves (Markdown, as in docs/px4.md); then the same per record, over its whole fleet. The airframe
options override `sitl.fake.dynamics.Airframe`.
"""

from __future__ import annotations

import argparse
from dataclasses import fields
from pathlib import Path

from clipswarm_gcs.sitl.fake.dynamics import Airframe
from clipswarm_gcs.sitl.fidelity import (RMS_TOLERANCE_M, WORST_TOLERANCE, Comparison, compare, fidelity_table,
                                         record_comparison, shared_records, shared_streams)

DATA = Path(__file__).resolve().parent.parent / "tests" / "data" / "px4-sitl"


def summary(what: str, rows: list[Comparison]) -> str:
    worst_ok = sum(abs(r.worst_ratio - 1) <= WORST_TOLERANCE for r in rows)
    rms_ok = sum(r.rms_diff_m <= RMS_TOLERANCE_M for r in rows)
    return (f"{what}: worst within {WORST_TOLERANCE:.0%} on {worst_ok}/{len(rows)}, RMS difference <= "
            f"{RMS_TOLERANCE_M} m on {rms_ok}/{len(rows)}, both on {sum(r.ok for r in rows)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--seeds", type=int, default=6, help="seeded runs of the wandering fake per stream")
    defaults = Airframe()
    for f in fields(Airframe):
        parser.add_argument(f"--{f.name.replace('_', '-')}", dest=f.name, type=float, default=getattr(defaults, f.name))
    args = parser.parse_args()
    airframe = Airframe(**{f.name: getattr(args, f.name) for f in fields(Airframe)})
    streams = shared_streams(args.data)
    mean = [compare(s, airframe) for s in streams]
    wander = [compare(s, airframe, wander_seeds=args.seeds) for s in streams]
    print(fidelity_table(mean, wander))
    records = shared_records(args.data)
    print("\nWhole records (worst vehicle):\n")
    print(fidelity_table([record_comparison(r, airframe) for r in records],
                         [record_comparison(r, airframe, wander_seeds=args.seeds) for r in records]))
    print(f"\n{airframe}\n{summary('mean model', mean)}\n{summary(f'wandering ({args.seeds} seeds)', wander)}")


if __name__ == "__main__":
    main()
