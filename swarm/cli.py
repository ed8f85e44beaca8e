"""The ``swarm`` command line: argparse at the edge, everything else in typed functions.

    swarm launch [SCENARIO] [--record PATH] [--summary PATH] [--set key=value ...]
    swarm batch [SCENARIO] [--set key=value ...] [--json PATH]
    swarm router --listen ENDPOINT
    swarm medium --run RUN --connect ENDPOINT [--scenario PATH] [--set ...] [--realtime F]
    swarm robot --run RUN --connect ENDPOINT --id ID
    swarm recorder --run RUN --connect ENDPOINT --output PATH --dt-s DT [--rssi-robot ID]
    swarm report SESSION.rrd [--json PATH] [--png PATH]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
from pathlib import Path

from swarm.wire.bus import DEFAULT_ENDPOINT, BusConfig
from swarm.core.scenario import ScenarioError, load_scenario
from swarm.runtime.exits import ExitCode
from swarm.runtime.process import OutputPathError, output_path


def _pace(text: str) -> float:
    """A real-time factor: a finite number > 0 (argparse type)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _scenario_args(p: argparse.ArgumentParser, positional: bool) -> None:
    if positional:
        p.add_argument("scenario", nargs="?", help="scenario TOML file or shipped name (default: the embedded demo)")
    else:
        p.add_argument("--scenario", help="scenario TOML file or shipped name (default: the embedded demo)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. radio.sigma=0.2 or robots.r1.position=[1,2,0]")


def _bus_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", required=True, help="run id shared by every process of the run")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help=f"router endpoint to connect to (default {DEFAULT_ENDPOINT})")
    p.add_argument("--lease-ms", type=int, default=None, help="liveliness lease of this process's session")
    p.add_argument("--credentials", default=None, metavar="PATH", help="JSON file with this process's user and password")
    p.add_argument("--tls-ca", default=None, metavar="PEM", help="CA that signed the routers' TLS certificate")
    p.add_argument("--tls-client-certificate", default=None, metavar="PEM", help="mutual TLS: this session's certificate")
    p.add_argument("--tls-client-key", default=None, metavar="PEM", help="mutual TLS: this session's key")


def _router_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--auth-dictionary", default=None, metavar="PATH", help="user:password file; others are refused")
    p.add_argument("--acl", default=None, metavar="PATH", help="access_control configuration (JSON) to enforce")
    p.add_argument("--tls-certificate", default=None, metavar="PEM", help="this router's TLS certificate")
    p.add_argument("--tls-key", default=None, metavar="PEM", help="this router's TLS private key")
    p.add_argument("--zid", default=None, metavar="HEX", help="this router's Zenoh id (names it in an ACL)")


def _router_config(args, listen: tuple[str, ...]) -> BusConfig:
    """A router session listening on ``listen`` (and linked to ``--connect`` routers, if any)."""
    acl = None if args.acl is None else Path(args.acl).read_text()
    user = password = None
    if getattr(args, "credentials", None):
        from swarm.runtime.security import read_credentials  # only secured runs pay for its imports

        creds = read_credentials(args.credentials)
        user, password = creds.user, creds.password
    links = tuple(c for c in (getattr(args, "connect", None) or ()) if not c.startswith("rerun"))
    extra = (("id", json.dumps(args.zid)),) if args.zid else ()
    return BusConfig(connect=links, listen=listen, mode="router", lease_ms=args.lease_ms,
                     auth_dictionary=args.auth_dictionary, access_control=acl, user=user, password=password,
                     tls_ca=getattr(args, "tls_ca", None), tls_certificate=args.tls_certificate, tls_key=args.tls_key,
                     tls_client_certificate=getattr(args, "tls_client_certificate", None),
                     tls_client_key=getattr(args, "tls_client_key", None), extra=extra)


def _split_connect(args) -> tuple[tuple[str, ...], list[str]]:
    """Zenoh endpoints and Rerun viewer URLs (``rerun+http://...``) given to ``--connect``."""
    given = args.connect or []
    viewers = [c for c in given if c.startswith("rerun")]
    endpoints = tuple(c for c in given if not c.startswith("rerun")) or (DEFAULT_ENDPOINT,)
    return endpoints, viewers


def _bus_config(args) -> BusConfig:
    user = password = None
    if args.credentials:
        from swarm.runtime.security import read_credentials  # only secured runs pay for its imports

        creds = read_credentials(args.credentials)
        user, password = creds.user, creds.password
    return BusConfig(connect=_split_connect(args)[0], lease_ms=args.lease_ms, user=user, password=password,
                     tls_ca=args.tls_ca, tls_client_certificate=args.tls_client_certificate,
                     tls_client_key=args.tls_client_key)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swarm", description="RSSI global localization for robot swarms over Zenoh")
    parser.add_argument("--exit-with-stdin", action="store_true",
                        help="stop (as on SIGTERM) when standard input closes: how a launcher reaches a "
                             "process behind ssh, where its signals stop at the local client")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("launch", help="run a multi-process swarm and record it")
    _scenario_args(p, positional=True)
    # Output paths are checked as arguments: before a viewer opens or anything runs.
    p.add_argument("--record", default="session.rrd", type=output_path, help="the .rrd file to write (default session.rrd)")
    p.add_argument("--summary", default=None, type=output_path, help="write the run's summary JSON here")
    p.add_argument("--realtime", type=_pace, default=None, metavar="FACTOR", help="pace sim time to FACTOR x wall time")
    p.add_argument("--connect-viewer", default=None, metavar="URL", help="also stream to a Rerun viewer at URL")
    p.add_argument("--viewer", action="store_true",
                   help="open a live Rerun viewer (where a display exists; else say how to connect one)")
    p.add_argument("--transport", choices=("router", "embedded"), default="router",
                   help="a separate router process (default), or the medium hosting the router")
    p.add_argument("--hosts", default=None, metavar="HOSTS.toml",
                   help="place processes on hosts (shell prefixes such as 'ip netns exec NAME' or 'ssh HOST')")

    p = sub.add_parser("batch", help="run a scenario in the in-process batch simulator")
    _scenario_args(p, positional=True)
    p.add_argument("--json", default=None, type=output_path, help="write the fixes as JSON here")

    p = sub.add_parser("router", help="run the Zenoh router")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT", help=f"default {DEFAULT_ENDPOINT}")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="another host's router to link with (repeatable)")
    p.add_argument("--lease-ms", type=int, default=None)
    p.add_argument("--credentials", default=None, metavar="PATH", help="user and password to link with others")
    p.add_argument("--tls-ca", default=None, metavar="PEM", help="CA that signed the other routers' certificate")
    p.add_argument("--tls-client-certificate", default=None, metavar="PEM", help="mutual TLS: certificate to link with")
    p.add_argument("--tls-client-key", default=None, metavar="PEM", help="mutual TLS: key to link with")
    _router_args(p)

    p = sub.add_parser("medium", help="run the radio-medium service")
    _bus_args(p)
    _scenario_args(p, positional=False)
    p.add_argument("--wait-for", default="", help="comma-separated services to wait for before tick 0")
    p.add_argument("--ack-from", default="",
                   help="comma-separated consumers whose acknowledgement of the end of the run to wait for")
    p.add_argument("--listen", default=None, metavar="ENDPOINT",
                   help="host the router in the medium's own session, listening here (instead of --connect)")
    _router_args(p)
    p.add_argument("--realtime", type=_pace, default=None, metavar="FACTOR")
    p.add_argument("--start-timeout", type=float, default=60.0, help="seconds to wait for every member")

    p = sub.add_parser("robot", help="run one robot")
    _bus_args(p)
    p.add_argument("--id", required=True, help="the robot's id in the scenario")

    sub.add_parser("spawner", help="(internal) fork robot processes for the launcher (swarm/spawner.py)")

    p = sub.add_parser("recorder", help="record a run to .rrd (--connect rerun+http://... also streams to a viewer)")
    _bus_args(p)
    p.add_argument("--output", required=True)
    p.add_argument("--dt-s", type=float, required=True, help="tick length, for the sim_time timeline")
    p.add_argument("--connect-viewer", default=None, metavar="URL", help="a Rerun viewer's gRPC URL")
    p.add_argument("--rssi-robot", default=None, metavar="ID",
                   help="the robot whose inboxes it records as RSSI (default: the first agent of the first truth)")

    p = sub.add_parser("report", help="summarize a recorded session (.rrd) without re-running it")
    p.add_argument("session", help="the .rrd file a run recorded")
    p.add_argument("--json", default=None, metavar="PATH", help="write the fixes (summary format) as JSON here")
    p.add_argument("--png", default=None, metavar="PATH", help="write a figure here (needs the report extra)")
    return parser


def exit_with_stdin() -> None:
    """SIGTERM this process once its standard input reaches end of file (a daemon thread)."""

    def watch() -> None:
        while sys.stdin.buffer.read1(65536):
            pass
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="exit-with-stdin", daemon=True).start()


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.exit_with_stdin:
        exit_with_stdin()
    if args.command == "launch" and args.hosts and args.transport == "embedded":
        parser.error("--hosts links one router per host: it needs --transport router")
    try:
        if args.command == "launch":
            from services.launcher import launch, spawn_viewer

            viewer_url = args.connect_viewer
            if args.viewer and viewer_url is None:
                viewer_url = spawn_viewer()
            return launch(args.scenario, tuple(args.overrides), args.record, args.summary, args.realtime,
                          viewer_url, args.transport, args.hosts)
        if args.command == "batch":
            return _batch(args)
        if args.command == "router":
            from services.router import serve_router

            return serve_router(_router_config(args, tuple(args.listen or (DEFAULT_ENDPOINT,))))
        if args.command == "medium":
            from services.medium import run_medium

            scenario = load_scenario(args.scenario, args.overrides)
            wait_for = tuple(s for s in args.wait_for.split(",") if s)
            if args.listen:
                bus_config = _router_config(args, (args.listen,))
            else:
                bus_config = _bus_config(args)
            ack_from = tuple(s for s in args.ack_from.split(",") if s)
            return run_medium(scenario, args.run, bus_config, wait_for, args.realtime, args.start_timeout, ack_from)
        if args.command == "robot":
            from services.robot import run_robot

            return run_robot(args.run, args.id, _bus_config(args))
        if args.command == "spawner":
            from services.spawner import serve_spawner

            return serve_spawner()
        if args.command == "recorder":
            from services.recorder import run_recorder

            viewers = _split_connect(args)[1] + ([args.connect_viewer] if args.connect_viewer else [])
            return run_recorder(args.run, _bus_config(args), args.output, args.dt_s, viewers, args.rssi_robot)
        if args.command == "report":
            from services.report import ReportError, report

            try:
                return report(args.session, args.json, args.png)
            except ReportError as exc:
                print(f"swarm: error: {exc}", file=sys.stderr)
                return 1
    except (ScenarioError, OutputPathError) as exc:
        print(f"swarm: error: {exc}", file=sys.stderr)
        return ExitCode.USAGE
    return ExitCode.USAGE


def _batch(args) -> int:
    from swarm.core.evaluate import format_table, per_robot_table
    from swarm.core.sim import run_batch

    scenario = load_scenario(args.scenario, args.overrides)
    result = run_batch(scenario)
    print(format_table(per_robot_table(result.fixes)))
    print(f"swarm: batch {'finished' if result.completed else 'stopped at max_ticks'} after {result.ticks} ticks")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"seed": scenario.seed, "ticks": result.ticks, "fixes": [r.to_dict() for r in result.fixes]}, f, indent=2)
    return ExitCode.OK if result.completed else ExitCode.INCOMPLETE  # as swarm launch


if __name__ == "__main__":
    raise SystemExit(main())
