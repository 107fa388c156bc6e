"""Command line of the ground station. For now: `groundstation helix`, the helix sampled along time."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from flightstack.cli import CliError, add_helix_arguments, helix_from_args
from flightstack.reference.layout import R_POS, R_VEL

#: `replay --web` defaults: this machine only, Rerun's own default ports (its --web-viewer-port and --port).
REPLAY_BIND = "127.0.0.1"
REPLAY_WEB_PORT = 9090
REPLAY_GRPC_PORT = 9876
#: Wall seconds `replay --web` waits for the viewer's page to answer, and for the viewer to stop when asked.
REPLAY_READY_S = 60.0
REPLAY_STOP_S = 10.0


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

    fl = sub.add_parser("fly", help="fly the helix with a PX4-compatible vehicle and log it to Rerun",
                        description="Wait for the vehicle, check its health, upload the helix mission and read it "
                                    "back (--via mission) or stream it as offboard setpoints (--via offboard), arm, "
                                    "fly, land, and print the cross-track error to the analytic helix.")
    fl.add_argument("--connect", default="udpin:0.0.0.0:14550",
                    help="the vehicle's link, pymavlink style: udpin:HOST:PORT or udpout:HOST:PORT")
    fl.add_argument("--signing-key-file", default=None, metavar="FILE",
                    help="sign with this MAVLink 2 key and accept only signed vehicle messages")
    fl.add_argument("--via", choices=("mission", "offboard"), default="mission")
    add_helix_arguments(fl)
    fl.add_argument("--points", type=int, default=None, help="helix waypoints of the mission")
    fl.add_argument("--log-dir", default="logs", help="folder for the .rrd log")
    fl.add_argument("--rerun", default=None, metavar="URL", help="also stream to a running Rerun viewer")
    fl.add_argument("--timeout", type=float, default=30.0, help="wall seconds to wait for each step")
    fl.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    fl.add_argument("--vehicles", type=int, default=None, metavar="N",
                    help="fly a swarm: the first N vehicles heard on --connect, each its own helix at once")
    fl.add_argument("--sysids", default=None, metavar="LIST",
                    help="fly a swarm: the vehicles of these system ids (comma-separated)")
    fl.set_defaults(func=cmd_fly)

    sm = sub.add_parser("summary", help="recompute a flight's figures from its .rrd log (no viewer needed)")
    sm.add_argument("log", help="the .rrd file")
    sm.add_argument("--json", action="store_true", help="one JSON object")
    sm.set_defaults(func=cmd_summary)

    im = sub.add_parser("import", help="convert a MAVLink telemetry log (.tlog) into the ground station's Rerun layout",
                        description="Convert a .tlog (QGroundControl, MAVProxy, `groundstation fly`; any MAVLink "
                                    "vehicle) into a .rrd that `groundstation summary` and `replay` read. A damaged "
                                    "log is converted up to the damage, with a warning naming its byte offset. The "
                                    "helix options say which helix the flight may have flown (as given to fly).")
    im.add_argument("tlog", help="the .tlog file")
    im.add_argument("--out", default=None, metavar="FILE.rrd", help="the .rrd to write (default: FILE-imported.rrd)")
    im.add_argument("--sysid", type=int, default=None, metavar="N",
                    help="the vehicle's system id (default: the first vehicle HEARTBEAT's)")
    add_helix_arguments(im)
    im.add_argument("--json", action="store_true", help="one JSON object")
    im.set_defaults(func=cmd_import)

    rp = sub.add_parser("replay", help="open a .rrd log in the Rerun viewer shipped with rerun-sdk")
    rp.add_argument("log", help="the .rrd file")
    rp.add_argument("--web", action="store_true", help="serve the web viewer (headless machines) and print its address")
    rp.add_argument("--bind", default=None, metavar="ADDR",
                    help=f"with --web: IP address to serve on (default {REPLAY_BIND}, this machine only; "
                         "0.0.0.0 or :: = every interface)")
    rp.add_argument("--web-port", default=None, metavar="PORT",
                    help=f"with --web: HTTP port of the viewer page (default {REPLAY_WEB_PORT})")
    rp.add_argument("--grpc-port", default=None, metavar="PORT",
                    help=f"with --web: port of the gRPC server the page reads the log from "
                         f"(default {REPLAY_GRPC_PORT})")
    rp.set_defaults(func=cmd_replay)

    ms = sub.add_parser("mission", help="write the helix as a mission file (QGC WPL 110) for MAVProxy / QGC")
    add_helix_arguments(ms)
    ms.add_argument("--points", type=int, default=None, help="helix waypoints (default: dense enough for 5 cm)")
    ms.add_argument("--home", default="47.397742,8.545594,488.0", help="home LAT,LON,ALT (the vehicle's)")
    ms.add_argument("--out", default="-", help="file to write (default: standard output)")
    ms.set_defaults(func=cmd_mission)
    return parser


def cmd_fly(args: argparse.Namespace) -> int:
    """Fly the helix and print the summary; nonzero exit with the reason on failure."""
    import signal
    from pathlib import Path

    from groundstation.fly import Flight, FlightConfig
    from groundstation.link import FlightError

    helix = helix_from_args(args)
    if not (args.timeout > 0 and args.timeout < 1e6):
        raise CliError("--timeout must be a positive number of seconds")
    if args.points is not None and not 2 <= args.points <= 1990:
        raise CliError("--points must be between 2 and 1990")
    from flightstack.mavlink.signing import SigningKeyError, key_option
    try:
        key = key_option(args.signing_key_file)
    except SigningKeyError as exc:
        raise CliError(str(exc)) from None
    config = FlightConfig(connect=args.connect, via=args.via, helix=helix, log_dir=Path(args.log_dir),
                          rerun_url=args.rerun, timeout_s=args.timeout, points=args.points, signing_key=key)

    def recorder(path, helix, controller, via, rerun_url, **swarm):
        from groundstation.recorder import FlightRecorder
        from groundstation.summary import mission_helix_items

        items = mission_helix_items(args.points) if via == "mission" else None
        return FlightRecorder(path, helix, controller=controller, via=via, rerun_url=rerun_url, helix_items=items,
                              **swarm)

    def stop(signum, _frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    if args.vehicles is not None or args.sysids is not None:
        return _fly_swarm(args, config, recorder, stop)

    # both installed explicitly: a SIGINT ignored by whoever started us (a background job of a script) would
    # otherwise be ignored here too, and the flight would go on after Ctrl-C or `kill -INT`
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    flight = None
    summary = None
    try:
        flight = Flight(config, recorder)
        summary = flight.run()
        code = 0
    except FlightError as exc:
        summary = {"ok": False, "error": str(exc)}
        code = 1
    except KeyboardInterrupt as exc:
        summary = {"ok": False, "error": f"interrupted ({exc or 'SIGINT'})"}
        code = 130
    finally:
        if flight is not None:
            flight.close()
            if summary is not None and getattr(flight, "log_path", None):
                summary.setdefault("log", str(flight.log_path))
    if args.json:
        print(json.dumps(summary))
    elif summary.get("ok"):
        print(f"helix flown by {summary['controller']} via {summary['via']}: max cross-track "
              f"{summary['max_cross_track_m'] * 100:.2f} cm, RMS {summary['rms_cross_track_m'] * 100:.2f} cm "
              f"over {summary['duration_s']:.1f} s")
        truth = truth_line(summary)
        if truth:
            print(truth)
        print(f"log: {summary['log']}  (open it with: groundstation replay {summary['log']})")
    else:
        print(f"groundstation: error: {summary['error']}", file=sys.stderr)
        if summary.get("log"):
            print(f"log so far: {summary['log']}", file=sys.stderr)
    return code


def _fly_swarm(args: argparse.Namespace, config, recorder, stop) -> int:
    """`fly --vehicles N` / `--sysids LIST`: every vehicle's helix at once; one line per vehicle, the swarm's."""
    import signal

    from groundstation.link import FlightError
    from groundstation.swarm import fly_swarm

    if args.vehicles is not None and args.sysids is not None:
        raise CliError("--vehicles and --sysids: give one of them")
    sysids = None
    if args.sysids is not None:
        try:
            sysids = sorted({int(v) for v in args.sysids.split(",")})
        except ValueError:
            raise CliError("--sysids must be system ids separated by commas, e.g. 1,2,3") from None
        if not sysids or not all(1 <= v <= 250 for v in sysids):
            raise CliError("--sysids must be system ids between 1 and 250")
    if args.vehicles is not None and not 1 <= args.vehicles <= 250:
        raise CliError("--vehicles must be between 1 and 250")
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    quiet = args.json
    try:
        summary = fly_swarm(config, recorder, args.vehicles, sysids,
                            on_line=(lambda _t: None) if quiet else (lambda t: print(t, flush=True)))
    except FlightError as exc:
        summary = {"ok": False, "error": str(exc)}
    except KeyboardInterrupt as exc:
        summary = {"ok": False, "error": f"interrupted ({exc or 'SIGINT'})"}
    if args.json:
        print(json.dumps(summary))
    elif "error" in summary:
        print(f"groundstation: error: {summary['error']}", file=sys.stderr)
    else:
        worst, median = summary["worst_max_cross_track_m"], summary["median_max_cross_track_m"]
        figures = "" if worst is None else (f": max cross-track worst {worst * 100:.2f} cm, median "
                                            f"{median * 100:.2f} cm")
        print(f"swarm: {summary['completed']} of {summary['vehicles']} vehicles flew the helix{figures}")
        for sysid, error in summary["failed"].items():
            print(f"  sysid {sysid} failed: {error}")
        print(f"log: {summary['log']}")
    if "error" in summary:
        return 1 if not summary["error"].startswith("interrupted") else 130
    return 0 if summary["ok"] else 1


def cmd_summary(args: argparse.Namespace) -> int:
    """Print the metrics recomputed from a log."""
    from groundstation.summary import summarize

    try:
        summary = summarize(args.log)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps(summary))
        return 0
    if summary.get("swarm"):
        worst, median = summary["worst_max_cross_track_m"], summary["median_max_cross_track_m"]
        print(f"{args.log}: a swarm of {summary['vehicles']}, {summary['with_helix']} with a helix"
              + ("" if worst is None else f": max cross-track worst {worst * 100:.2f} cm, median "
                                          f"{median * 100:.2f} cm"))
        for sysid, one in summary["by_sysid"].items():
            if one.get("max_cross_track_m") is not None:
                print(f"  sysid {sysid}: max {one['max_cross_track_m'] * 100:.2f} cm, RMS "
                      f"{one['rms_cross_track_m'] * 100:.2f} cm over {one['duration_s']:.1f} s")
            else:
                print(f"  sysid {sysid}: {one.get('error') or flight_line(one) or 'no helix'}")
        if not summary.get("complete", True):
            print("note: the file has no footer (the recording was cut)")
        return 0
    print(f"{args.log}: {summary.get('controller') or '?'} via {summary.get('via') or '?'}, "
          f"{summary['samples']} positions over {summary['duration_s']:.1f} s of vehicle time")
    if summary.get("max_cross_track_m") is not None:
        print(f"cross-track to the helix: max {summary['max_cross_track_m'] * 100:.2f} cm, "
              f"RMS {summary['rms_cross_track_m'] * 100:.2f} cm (window: {summary.get('window_rule')})")
    flown = flight_line(summary)
    if flown:
        print(flown)
    truth = truth_line(summary)
    if truth:
        print(truth)
    if not summary.get("complete", True):
        print("note: the file has no footer (the recording was cut)")
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    """Convert a .tlog to a .rrd; print what was converted (and a warning for a damaged log)."""
    from groundstation.tlog_import import import_tlog

    helix = helix_from_args(args)
    if args.sysid is not None and not 1 <= args.sysid <= 255:
        raise CliError("--sysid must be between 1 and 255")
    try:
        result = import_tlog(args.tlog, args.out, args.sysid, helix)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if result.damage:
        print(f"groundstation: warning: {args.tlog} is damaged at {result.damage}; converted the "
              f"{result.records} records before it", file=sys.stderr)
    if args.json:
        print(json.dumps({"out": str(result.out), "frames": result.frames, "records": result.records,
                          "damage": result.damage, "sysid": result.sysid, "autopilot": result.autopilot,
                          "helix": result.helix, "positions": result.positions, "unknown_kinds": result.unknown_kinds,
                          "other_systems": result.other_systems, "seconds": result.seconds}))
        return 0
    print(f"{result.out}: {result.frames} frames of system {result.sysid} ({result.positions} positions"
          f"{', a helix flight' if result.helix else ''}) from {result.records} records in {result.seconds:.2f} s; "
          f"{len(result.unknown_kinds)} kinds not in the layout (named on /status/import)")
    return 0


def flight_line(summary: dict) -> str | None:
    """The human line of what a flight without a helix was (duration, distance, max altitude, modes)."""
    if summary.get("helix", True):
        return None
    alt = summary.get("max_altitude_m")
    return (f"no helix in this log: a flight of {summary['duration_s']:.1f} s, {summary['distance_m']:.1f} m flown, "
            f"max altitude {'?' if alt is None else f'{alt:.1f}'} m, modes: {', '.join(summary['modes']) or 'none'}")


def truth_line(summary: dict) -> str | None:
    """The human line about the ground truth of a summary (cross-track in cm), None for a log without word of it."""
    if summary.get("truth_max_cross_track_m") is not None:
        return (f"ground truth (HIL_STATE_QUATERNION): max cross-track {summary['truth_max_cross_track_m'] * 100:.2f}"
                f" cm, RMS {summary['truth_rms_cross_track_m'] * 100:.2f} cm over {summary['truth_samples']} samples "
                "(the figures above are the vehicle's estimate)")
    if summary.get("truth_logged"):
        return "ground truth: logged, but no sample in the helix window"
    if summary.get("truth_status"):
        return summary["truth_status"]
    return None


def _port(option: str, text: str | None, default: int) -> int:
    """A TCP port 1..65535 from an option's text (default if None); CliError otherwise."""
    if text is None:
        return default
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 1 <= port <= 65535:
        raise CliError(f"{option} must be a TCP port 1-65535, got {text!r}")
    return port


def replay_web_options(args: argparse.Namespace) -> tuple[str, int, int]:
    """(bind IP, web port, gRPC port) of `replay`; CliError for a bad address or port, or options without --web."""
    import ipaddress

    given = [name for name, v in (("--bind", args.bind), ("--web-port", args.web_port),
                                  ("--grpc-port", args.grpc_port)) if v is not None]
    if given and not args.web:
        raise CliError(f"{', '.join(given)}: only with --web (the native viewer takes no address)")
    bind = REPLAY_BIND if args.bind is None else args.bind
    try:
        bind = str(ipaddress.ip_address(bind))
    except ValueError:
        raise CliError(f"--bind must be an IP address (e.g. 127.0.0.1, 0.0.0.0, ::), got {bind!r}") from None
    web_port = _port("--web-port", args.web_port, REPLAY_WEB_PORT)
    grpc_port = _port("--grpc-port", args.grpc_port, REPLAY_GRPC_PORT)
    if web_port == grpc_port:
        raise CliError("--web-port and --grpc-port must differ")
    return bind, web_port, grpc_port


def _reach(bind: str) -> str:
    """The IP address a client on this machine reaches a server bound on `bind` at (a wildcard: loopback)."""
    import ipaddress

    ip = ipaddress.ip_address(bind)
    if ip.is_unspecified:
        ip = ipaddress.ip_address("::1" if ip.version == 6 else "127.0.0.1")
    return str(ip)


def replay_url(bind: str, web_port: int, grpc_port: int) -> str:
    """The address of the served viewer page with its log source (a wildcard bind is reached on loopback)."""
    from urllib.parse import quote

    ip = _reach(bind)
    host = f"[{ip}]" if ":" in ip else ip
    source = f"rerun+http://{host}:{grpc_port}/proxy"
    return f"http://{host}:{web_port}/?url={quote(source, safe='')}"


def _check_free(bind: str, port: int, option: str) -> None:
    import socket

    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((bind, port))
        except OSError as exc:
            raise CliError(f"cannot serve on {bind} port {port} ({option}): {exc.strerror}") from None


def _answers(bind: str, port: int) -> bool:
    import socket

    try:
        with socket.create_connection((_reach(bind), port), timeout=1.0):
            return True
    except OSError:
        return False


def cmd_replay(args: argparse.Namespace) -> int:
    """Open the log in the viewer from the same rerun-sdk wheel (the .rrd needs that version).

    --web: serve the web viewer (`rerun --serve-web`, no browser started) on --bind (127.0.0.1 unless told), print
    its address once the page answers, and stop the viewer's whole process group on Ctrl-C / SIGTERM."""
    import os
    import signal
    import subprocess
    import time
    from pathlib import Path

    bind, web_port, grpc_port = replay_web_options(args)
    if not Path(args.log).is_file():
        raise CliError(f"no such log file: {args.log}")
    rerun = Path(sys.executable).parent / "rerun"
    if not args.web:
        try:
            return subprocess.call([str(rerun), args.log], env=dict(os.environ))
        except OSError as exc:
            raise CliError(f"cannot start the Rerun viewer: {exc}") from None
        except KeyboardInterrupt:
            return 130
    _check_free(bind, web_port, "--web-port")
    _check_free(bind, grpc_port, "--grpc-port")
    command = [str(rerun), "--serve-web", "--bind", bind, "--web-viewer-port", str(web_port), "--port",
               str(grpc_port), args.log]

    def stop(signum, _frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    try:
        viewer = subprocess.Popen(command, env=dict(os.environ), start_new_session=True)
    except OSError as exc:
        raise CliError(f"cannot start the Rerun viewer: {exc}") from None
    try:
        deadline = time.monotonic() + REPLAY_READY_S
        while not _answers(bind, web_port):
            if viewer.poll() is not None:
                raise CliError(f"the Rerun web viewer stopped (exit {viewer.returncode}) before serving")
            if time.monotonic() > deadline:
                raise CliError(f"the Rerun web viewer did not answer on port {web_port} in {REPLAY_READY_S:g} s")
            time.sleep(0.05)
        shown = f"[{bind}]" if ":" in bind else bind
        print(f"serving the web viewer on {shown}: open {replay_url(bind, web_port, grpc_port)} (Ctrl-C to stop)",
              flush=True)
        return viewer.wait()
    except KeyboardInterrupt:
        return 130
    finally:
        _stop_group(viewer)


def _stop_group(proc) -> None:
    """SIGTERM the process group of `proc` (a new session: the rerun wrapper and the viewer it runs), SIGKILL what
    is left of it after REPLAY_STOP_S."""
    import os
    import signal
    import subprocess
    import time

    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    deadline = time.monotonic() + REPLAY_STOP_S
    try:
        proc.wait(timeout=REPLAY_STOP_S)
    except subprocess.TimeoutExpired:
        pass
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def cmd_mission(args: argparse.Namespace) -> int:
    """Write the helix mission as a QGC WPL 110 file."""
    from flightstack.cli import vector3
    from groundstation.mission import DEFAULT_POINTS, helix_mission, to_qgc_wpl

    helix = helix_from_args(args)
    try:
        home = vector3(args.home)
    except argparse.ArgumentTypeError as exc:
        raise CliError(f"--home: {exc}") from None
    if not (-90 <= home[0] <= 90 and -180 <= home[1] <= 180):
        raise CliError("--home must be LAT,LON,ALT with |LAT| <= 90 and |LON| <= 180")
    points = DEFAULT_POINTS if args.points is None else args.points
    if not 2 <= points <= 1990:
        raise CliError("--points must be between 2 and 1990 (the vehicle stores 2000 items)")
    text = to_qgc_wpl(helix_mission(helix, home, points), home)
    if args.out == "-":
        sys.stdout.write(text)
    else:
        try:
            with open(args.out, "w") as f:
                f.write(text)
        except OSError as exc:
            raise CliError(f"cannot write {args.out}: {exc.strerror}") from None
    return 0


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
