"""Command line of the flightstack process: `flightstack compare` (batch Table 4.3)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from flightstack.reference.helix import Helix
from sitl.params import QuadrotorParams
from sitl.wind import WindField


class CliError(Exception):
    """A user mistake: printed as one line, exit code 2."""


def finite_float(text: str) -> float:
    """argparse type: a finite number."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number: {text!r}")
    return v


def vector3(text: str) -> tuple[float, float, float]:
    """argparse type: three finite numbers 'X,Y,Z'."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers X,Y,Z, got {text!r}")
    return tuple(finite_float(p) for p in parts)  # type: ignore[return-value]


def add_helix_arguments(p: argparse.ArgumentParser) -> None:
    """The helix options shared by the commands (defaults of the seed)."""
    d = Helix()
    p.add_argument("--radius", type=finite_float, default=d.radius_m, help="helix radius, m")
    p.add_argument("--period", type=finite_float, default=d.period_s, help="time of one turn, s")
    p.add_argument("--climb", type=finite_float, default=d.climb_m_s, help="climb rate, m/s")
    p.add_argument("--altitude", type=finite_float, default=d.z0_m, help="start altitude z0, m")
    p.add_argument("--duration", type=finite_float, default=d.duration_s, help="flight time, s")
    p.add_argument("--ramp", type=finite_float, default=d.ramp_s, help="speed ramp at the start, s")


def helix_from_args(args: argparse.Namespace) -> Helix:
    """The Helix the options describe; CliError if it makes no sense."""
    try:
        return Helix(radius_m=args.radius, period_s=args.period, climb_m_s=args.climb, z0_m=args.altitude,
                     duration_s=args.duration, ramp_s=args.ramp)
    except ValueError as exc:
        raise CliError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of `flightstack`."""
    parser = argparse.ArgumentParser(prog="flightstack", description=__doc__)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    cmp = sub.add_parser("compare", help="regenerate the seed's Table 4.3 with seed and tuned gains",
                         description="Fly the helix with every controller x {seed, tuned} x {no wind, "
                                     "wind step} in batch (no MAVLink) and print the comparison.")
    cmp.add_argument("--json", action="store_true", help='print one JSON object {"rows": [...]}')
    cmp.add_argument("--controllers", default="pd,smc,bsc", help="comma-separated subset of pd,smc,bsc")
    cmp.add_argument("--gains", default=None,
                     help="comma-separated gain sets: seed, tuned, robust, or FILE.json (the named gains of one "
                          'controller, {"controller": "pd", "gains": {...}}; names left out keep the tuned value); '
                          "default seed,tuned for the seed profile, seed,tuned,robust for lab and field")
    add_helix_arguments(cmp)
    cmp.add_argument("--wind", type=vector3, default=(5.0, 5.0, 5.0),
                     help="wind of the wind cases, VX,VY,VZ m/s in the z-up world (default 5,5,5)")
    cmp.add_argument("--wind-at", type=finite_float, default=25.0, help="time of the wind step, sim s")
    cmp.add_argument("--drag", type=finite_float, default=QuadrotorParams().drag_n_s_per_m,
                     help="translational drag coefficient, N s/m")
    cmp.add_argument("--rate", type=finite_float, default=1000.0, help="physics and control rate, Hz")
    cmp.add_argument("--profile", default="seed",
                     help="vehicle profile: seed (the thesis's ideal model, Table 4.3), lab or field (rotors, "
                          "sensors, estimator, model error; see flightstack.profiles)")
    cmp.add_argument("--plant-mass-scale", type=finite_float, default=1.0,
                     help="the plant's mass over the controllers' model of it (model error; default 1)")
    cmp.add_argument("--plant-inertia-scale", type=finite_float, default=1.0,
                     help="the plant's inertia over the controllers' model of it (model error; default 1)")
    cmp.add_argument("--seeds", type=int, default=10, help="realistic profiles: how many seeds to fly (default 10)")
    cmp.add_argument("--seed", type=int, default=1, help="realistic profiles: the first seed (default 1)")
    cmp.add_argument("--rerun", default=None, metavar="FILE.rrd",
                     help="also write every run to one .rrd, one recording per run, to compare in the viewer")
    cmp.set_defaults(func=cmd_compare)

    run = sub.add_parser("run", help="run the emulated PX4-like vehicle over MAVLink/UDP",
                         description="Start the simulated quadrotor and speak MAVLink 2 like a PX4 SITL instance. "
                                     "Without --mavlink: a GCS link bound on 18570+N sending to 127.0.0.1:14550 "
                                     "and an API link bound on 14580+N sending to 127.0.0.1:14540+N (24540+N for "
                                     "N = 10 and N >= 40, where PX4's layout collides). --count runs many such "
                                     "instances.")
    run.add_argument("--controller", default=None,
                     help="inner loop: pd, smc or bsc (parameter CTRL_TYPE; default pd, or the stored value)")
    run.add_argument("--gains", default=None,
                     help="gain set: seed, tuned or robust (the gain parameters' defaults; default tuned on the seed "
                          "profile and robust on lab / field, or the stored set)")
    run.add_argument("--profile", default="seed",
                     help="vehicle profile: seed (the thesis's ideal model, default), lab or field (rotors with lag, "
                          "sensors, EKF, turbulence, model error; see flightstack.profiles)")
    run.add_argument("--seed", type=int, default=1,
                     help="case of a realistic profile: plant draw and every noise stream (default 1)")
    run.add_argument("--speedup", type=finite_float, default=1.0, help="sim time per wall time (1 = real time)")
    run.add_argument("--mavlink", action="append", default=[], metavar="URL",
                     help="udpin:HOST:PORT or udpout:HOST:PORT[,onboard]; repeatable")
    run.add_argument("--instance", type=int, default=0,
                     help="PX4 SITL instance number N (ports); with --count the first vehicle's")
    run.add_argument("--count", type=int, default=None, metavar="N",
                     help="run N vehicles (instances 0..N-1, sysids SYSID..SYSID+N-1, homes on a grid) in one "
                          "process per core; see flightstack.fleet for the ports")
    run.add_argument("--spacing", type=finite_float, default=None, metavar="M",
                     help="with --count: metres between neighbouring homes on the grid (default 5)")
    run.add_argument("--processes", type=int, default=None, metavar="K",
                     help="with --count: how many processes host the vehicles (default one per core)")
    run.add_argument("--gcs-port", type=int, default=None, metavar="PORT",
                     help="with --count: the UDP port on 127.0.0.1 every GCS link sends to (default 14550, "
                          "QGroundControl's)")
    run.add_argument("--fleet-part", default=None, help=argparse.SUPPRESS)  # START:STOP, a child of --count
    run.add_argument("--sysid", type=int, default=None,
                     help="MAVLink system id 1-250 (parameter MAV_SYS_ID; default 1, or the stored value)")
    run.add_argument("--home", type=vector3, default=None, help="home LAT,LON,ALT (deg, deg, m AMSL)")
    run.add_argument("--wind", type=vector3, default=(0.0, 0.0, 0.0), help="wind VX,VY,VZ m/s (z-up world)")
    run.add_argument("--wind-at", type=finite_float, default=0.0, help="sim time the wind starts, s")
    run.add_argument("--duration", type=finite_float, default=None, help="stop after this many sim seconds")
    run.add_argument("--signing-key-file", default=None, metavar="FILE",
                     help="enforce MAVLink 2 signing with this key (64 hex digits or 32 raw bytes)")
    run.add_argument("--state-dir", default=None, metavar="DIR",
                     help="keep the parameters and the accepted mission, fence and rally plans in DIR (created "
                          "if missing) and start from them; a stored value wins over --controller, --gains and "
                          "--sysid unless the option is given. Without it nothing is written")
    run.set_defaults(func=cmd_run)
    prm = sub.add_parser("params", help="write the parameter metadata (QGroundControl's JSON, as served over FTP)")
    prm.add_argument("--metadata", required=True, metavar="FILE", help="write the parameter metadata JSON to FILE")
    prm.add_argument("--gains", default="tuned", choices=("seed", "tuned", "robust"),
                     help="gain set of the defaults")
    prm.set_defaults(func=cmd_params)
    sup = sub.add_parser("support", help="print the MAVLink support table (messages, commands, streams) as Markdown")
    sup.set_defaults(func=cmd_support)
    from flightstack.study.command import add_parser as add_study_parser

    add_study_parser(sub)
    from flightstack.study.tune_command import add_parser as add_tune_parser

    add_tune_parser(sub)
    return parser


def cmd_support(args: argparse.Namespace) -> int:
    """Print the MAVLink support table."""
    from flightstack.mavlink.support import markdown

    print(markdown(), end="")
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    """Write the parameter metadata file."""
    from flightstack.param_metadata import write_metadata

    try:
        write_metadata(args.metadata, args.gains)
    except OSError as exc:
        raise CliError(f"cannot write {args.metadata}: {exc.strerror or exc}") from None
    print(f"parameter metadata written to {args.metadata}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """Validate the options and run the vehicle."""
    from flightstack.app import DEFAULT_HOME, RunConfig, run_main
    from flightstack.mavlink.link import LinkUrl, LinkUrlError
    from flightstack.state import StateError
    from flightstack.vehicle import CONTROLLER_ORDER

    given = frozenset(name for name in ("controller", "gains", "sysid") if getattr(args, name) is not None)
    args.controller = "pd" if args.controller is None else args.controller
    from flightstack.profiles import PROFILES
    if args.profile not in PROFILES:
        raise CliError(f"unknown profile {args.profile!r} (choose from {', '.join(PROFILES)})")
    if not 0 <= args.seed < 2**62:
        raise CliError("--seed must be a non-negative integer below 2^62")
    # the tuned set is the ideal model's optimum and diverges behind the realistic rotors' lag (issue 11)
    args.gains = ("tuned" if args.profile == "seed" else "robust") if args.gains is None else args.gains
    args.sysid = 1 if args.sysid is None else args.sysid
    if args.controller not in CONTROLLER_ORDER:
        raise CliError(f"unknown controller {args.controller!r} (choose from {', '.join(CONTROLLER_ORDER)})")
    from flightstack.control import GAIN_SETS
    if args.gains not in GAIN_SETS:
        raise CliError(f"unknown gain set {args.gains!r} (choose from {', '.join(GAIN_SETS)})")
    if not 0.01 <= args.speedup <= 10000:
        raise CliError("--speedup must be between 0.01 and 10000")
    from flightstack.ports import MAX_INSTANCE
    if not 0 <= args.instance <= (MAX_INSTANCE if args.count is not None else 99):
        raise CliError("--instance must be between 0 and 99 (0 and 999 with --count)")
    if not 1 <= args.sysid <= 250:
        raise CliError("--sysid must be between 1 and 250")
    if args.wind_at < 0:
        raise CliError("--wind-at must be a non-negative time in seconds")
    if args.duration is not None and args.duration <= 0:
        raise CliError("--duration must be positive")
    home = args.home or DEFAULT_HOME
    if not (-90 <= home[0] <= 90 and -180 <= home[1] <= 180 and -500 <= home[2] <= 10000):
        raise CliError("--home must be LAT,LON,ALT with |LAT| <= 90, |LON| <= 180 and ALT in -500..10000 m")
    links = []
    for text in args.mavlink:
        url, _, profile = text.partition(",")
        profile = profile or "normal"
        if profile not in ("normal", "onboard"):
            raise CliError(f"link profile {profile!r} unknown (normal or onboard)")
        try:
            LinkUrl.parse(url)
        except LinkUrlError as exc:
            raise CliError(str(exc)) from None
        links.append((url, profile, None))
    wind = WindField.step(args.wind, args.wind_at) if any(args.wind) else WindField.none()
    from flightstack.mavlink.signing import SigningKeyError, key_option
    try:
        key = key_option(args.signing_key_file)
    except SigningKeyError as exc:
        raise CliError(str(exc)) from None
    config = RunConfig(controller=args.controller, gains=args.gains, speedup=args.speedup, links=links,
                       instance=args.instance, system_id=args.sysid, home=home, wind=wind,
                       duration_s=args.duration, signing_key=key, state_dir=args.state_dir, given=given,
                       profile=args.profile, seed=args.seed)
    if args.state_dir is not None and not args.state_dir.strip():
        raise CliError("--state-dir needs a directory")
    if args.count is not None:
        return _run_fleet(args, config)
    if args.spacing is not None or args.processes is not None or args.gcs_port is not None:
        raise CliError("--spacing, --processes and --gcs-port go with --count")
    try:
        return run_main(config)
    except (OSError, ValueError, StateError) as exc:
        raise CliError(str(exc)) from None


def _run_fleet(args: argparse.Namespace, base) -> int:
    """`run --count N`: validate the fleet's options, then host a slice (--fleet-part) or start the processes."""
    import os

    from flightstack import fleet
    from flightstack.ports import MAX_INSTANCE

    count = args.count
    if not 1 <= count <= fleet.MAX_COUNT:
        raise CliError(f"--count must be between 1 and {fleet.MAX_COUNT}")
    if args.mavlink:
        raise CliError("--count gives every vehicle its own ports: --mavlink does not go with it")
    if base.instance + count - 1 > MAX_INSTANCE:
        raise CliError(f"--count {count} from --instance {base.instance} needs instances up to "
                       f"{base.instance + count - 1}; the port layout has 0-{MAX_INSTANCE}")
    if base.system_id + count - 1 > 250:
        raise CliError(f"--count {count} from sysid {base.system_id} needs sysids up to {base.system_id + count - 1};"
                       " MAVLink vehicles have 1-250")
    spacing_m = fleet.DEFAULT_SPACING_M if args.spacing is None else args.spacing
    if not 0.5 <= spacing_m <= 1000.0:
        raise CliError("--spacing must be between 0.5 and 1000 m")
    from flightstack.ports import GCS_DEST_PORT
    gcs_port = GCS_DEST_PORT if args.gcs_port is None else args.gcs_port
    if not 1 <= gcs_port <= 65535:
        raise CliError("--gcs-port must be a UDP port (1-65535)")
    processes = min(os.cpu_count() or 1, count) if args.processes is None else args.processes
    if not 1 <= processes <= count:
        raise CliError(f"--processes must be between 1 and the count ({count})")
    if args.fleet_part is not None:
        try:
            start, stop = (int(v) for v in args.fleet_part.split(":"))
        except ValueError:
            raise CliError("--fleet-part must be START:STOP") from None
        if not 0 <= start < stop <= count:
            raise CliError("--fleet-part must be START:STOP within the count")
        instances = range(start, stop)
    else:
        try:
            fleet.check_ports(count, base.instance)
        except OSError as exc:
            raise CliError(str(exc)) from None
        if processes > 1:
            return fleet.run_fleet([sys.executable, "-m", "flightstack", *args.argv, "--fleet-part"], count,
                                   processes)
        instances = range(count)
    configs = [fleet.instance_config(base, i, count, spacing_m, gcs_port) for i in instances]
    try:
        return fleet.run_part(configs)
    except (OSError, ValueError) as exc:
        raise CliError(str(exc)) from None


def cmd_compare(args: argparse.Namespace) -> int:
    """Run the comparison and print it."""
    from flightstack.compare import CompareConfig, compare, format_table

    start = time.perf_counter()
    helix = helix_from_args(args)
    controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    if not controllers:
        raise CliError("--controllers needs at least one of pd,smc,bsc")
    if not 0 <= args.wind_at:
        raise CliError("--wind-at must be a non-negative time in seconds")
    if args.rate < 100 or args.rate > 100000 or 1e6 / args.rate != int(1e6 / args.rate):
        raise CliError("--rate must be between 100 and 100000 Hz and divide a second into whole microseconds")
    if args.gains is None:
        args.gains = "seed,tuned" if args.profile == "seed" else "seed,tuned,robust"
    gain_sets = tuple(g.strip() for g in args.gains.split(",") if g.strip())
    from flightstack.control.gains_file import GainsFileError, check_gain_list
    try:
        check_gain_list(gain_sets, controllers)
    except GainsFileError as exc:
        raise CliError(str(exc)) from None
    from flightstack.profiles import PROFILES
    if args.profile not in PROFILES:
        raise CliError(f"unknown profile {args.profile!r} (choose from {', '.join(PROFILES)})")
    for option, value in (("--plant-mass-scale", args.plant_mass_scale),
                          ("--plant-inertia-scale", args.plant_inertia_scale)):
        if not 0.1 <= value <= 10.0:
            raise CliError(f"{option} must be between 0.1 and 10")
    if not 1 <= args.seeds <= 100000:
        raise CliError("--seeds must be between 1 and 100000")
    if not 0 <= args.seed < 2**62:
        raise CliError("--seed must be a non-negative integer")
    try:
        params = QuadrotorParams(drag_n_s_per_m=args.drag)
        config = CompareConfig(controllers=controllers, gain_sets=gain_sets, helix=helix, profile=args.profile,
                               seeds=tuple(range(args.seed, args.seed + args.seeds)),
                               plant_mass_scale=args.plant_mass_scale, plant_inertia_scale=args.plant_inertia_scale,
                               wind=WindField.step(args.wind, args.wind_at), params=params, rate_hz=args.rate)
        kept: list | None = [] if args.rerun else None
        outcome = compare(config, kept)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if args.rerun:
        from flightstack.compare_rerun import write_all

        try:
            write_all(args.rerun, kept)
        except OSError as exc:
            raise CliError(f"cannot write {args.rerun}: {exc}") from None
    rows = outcome.rows
    runs_s = sum(r["wall_seconds"] for r in rows)
    if args.json:
        print(json.dumps({"rows": rows, "load_s": outcome.load_s, "load_s_by_controller": outcome.load_s_by_controller,
                          "runs_wall_seconds": runs_s, "total_wall_seconds": time.perf_counter() - start}))
    else:
        print(format_table(rows, config))
        print(f"\nkernel load (numba compile or cache load, once per controller, not in the runs' times): "
              f"{outcome.load_s:.2f} s")
        print(f"{len(rows)} runs in {runs_s:.2f} s wall ({time.perf_counter() - start:.2f} s in all)")
        if args.rerun:
            print(f"runs written to {args.rerun} (one recording each): .venv/bin/rerun {args.rerun}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `flightstack` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # as given: `run --count` passes it to its processes
    try:
        return args.func(args)
    except CliError as exc:
        print(f"flightstack: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
