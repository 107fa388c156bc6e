"""Command line of the ground station. For now: `groundstation helix`, the helix sampled along time."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from flightstack.cli import CliError, add_helix_arguments, helix_from_args
from flightstack.reference.layout import R_POS, R_VEL


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of `groundstation`."""
    parser = argparse.ArgumentParser(prog="groundstation", description=__doc__)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    hx = sub.add_parser("helix", help="print the helix reference sampled at N times (world z-up, m)")
    add_helix_arguments(hx)
    hx.add_argument("--points", type=int, default=51, help="number of samples (>= 2)")
    hx.add_argument("--json", action="store_true", help="one JSON object instead of CSV")
    hx.set_defaults(func=cmd_helix)
    return parser


def cmd_helix(args: argparse.Namespace) -> int:
    """Print t, x, y, z, vx, vy, vz of the helix at evenly spaced times."""
    helix = helix_from_args(args)
    if args.points < 2 or args.points > 1_000_000:
        raise CliError("--points must be between 2 and 1000000")
    t = np.linspace(0.0, helix.duration_s, args.points)
    refs = helix.sample(t)
    pos = refs[:, R_POS:R_POS + 3]
    vel = refs[:, R_VEL:R_VEL + 3]
    if args.json:
        print(json.dumps({"frame": "world z-up", "time_s": t.tolist(), "position_m": pos.tolist(),
                          "velocity_m_s": vel.tolist()}))
    else:
        print("t_s,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s")
        for ti, p, v in zip(t, pos, vel, strict=True):
            print(f"{ti:.3f},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},{v[0]:.6f},{v[1]:.6f},{v[2]:.6f}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `groundstation` console script."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except CliError as exc:
        print(f"groundstation: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
