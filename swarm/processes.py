"""The processes of a run (router, medium, robot, recorder): each one's options and entry point.

``PROCESSES`` is the one dispatch table from a process's command name to the options it takes
and the function that runs it. Two callers use it: the ``swarm`` command line
(:mod:`swarm.cli`, which adds the user's own commands ``launch``, ``batch`` and ``report``), and
the spawner's forked robots (:mod:`services.spawner`), which run :func:`main` on the argv the
launcher sent. So the spawner never imports the command line, and what a robot carries is only
this table and the robot's own code.

Every session option is read here, once: :func:`bus_config` for a process joining a router,
:func:`router_config` for a session that is a router (``swarm router``, or the medium hosting
the router with ``--listen``); both read ``--credentials`` through :func:`_login`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from swarm.core.scenario import ScenarioError, load_scenario
from swarm.runtime.exits import ExitCode
from swarm.wire.bus import DEFAULT_ENDPOINT, BusConfig


def pace(text: str) -> float:
    """A real-time factor: a finite number > 0 (argparse type)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def add_scenario_options(p: argparse.ArgumentParser, positional: bool) -> None:
    """The scenario (a positional argument or ``--scenario``) and its ``--set`` overrides."""
    if positional:
        p.add_argument("scenario", nargs="?", help="scenario TOML file or shipped name (default: the embedded demo)")
    else:
        p.add_argument("--scenario", help="scenario TOML file or shipped name (default: the embedded demo)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. radio.sigma=0.2 or robots.r1.position=[1,2,0]")


# --- the session options and the configs built from them --------------------------------------


def _client_options(p: argparse.ArgumentParser, ca_help: str) -> None:
    """What a session presents to the router it connects to: credentials and TLS."""
    p.add_argument("--lease-ms", type=int, default=None, help="liveliness lease of this process's session")
    p.add_argument("--credentials", default=None, metavar="PATH", help="JSON file with this process's user and password")
    p.add_argument("--tls-ca", default=None, metavar="PEM", help=ca_help)
    p.add_argument("--tls-client-certificate", default=None, metavar="PEM", help="mutual TLS: this session's certificate")
    p.add_argument("--tls-client-key", default=None, metavar="PEM", help="mutual TLS: this session's key")


def _member_options(p: argparse.ArgumentParser) -> None:
    """The options of a process that joins a run's router."""
    p.add_argument("--run", required=True, help="run id shared by every process of the run")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help=f"router endpoint to connect to (default {DEFAULT_ENDPOINT})")
    _client_options(p, "CA that signed the routers' TLS certificate")


def _router_options(p: argparse.ArgumentParser) -> None:
    """The options of a session that is a router: who it lets in, and its TLS identity."""
    p.add_argument("--auth-dictionary", default=None, metavar="PATH", help="user:password file; others are refused")
    p.add_argument("--acl", default=None, metavar="PATH", help="access_control configuration (JSON) to enforce")
    p.add_argument("--tls-certificate", default=None, metavar="PEM", help="this router's TLS certificate")
    p.add_argument("--tls-key", default=None, metavar="PEM", help="this router's TLS private key")
    p.add_argument("--zid", default=None, metavar="HEX", help="this router's Zenoh id (names it in an ACL)")


def _login(args: argparse.Namespace) -> tuple[str | None, str | None]:
    """The user and password in the ``--credentials`` file, or ``(None, None)`` without one."""
    if not args.credentials:
        return None, None
    from swarm.runtime.security import read_credentials  # only secured runs pay for its imports

    credentials = read_credentials(args.credentials)
    return credentials.user, credentials.password


def split_connect(args: argparse.Namespace) -> tuple[tuple[str, ...], list[str]]:
    """Zenoh endpoints and Rerun viewer URLs (``rerun+http://...``) given to ``--connect``."""
    given = args.connect or []
    viewers = [c for c in given if c.startswith("rerun")]
    endpoints = tuple(c for c in given if not c.startswith("rerun")) or (DEFAULT_ENDPOINT,)
    return endpoints, viewers


def bus_config(args: argparse.Namespace) -> BusConfig:
    """A session joining the router at ``--connect``."""
    user, password = _login(args)
    return BusConfig(connect=split_connect(args)[0], lease_ms=args.lease_ms, user=user, password=password,
                     tls_ca=args.tls_ca, tls_client_certificate=args.tls_client_certificate,
                     tls_client_key=args.tls_client_key)


def router_config(args: argparse.Namespace, listen: tuple[str, ...]) -> BusConfig:
    """A router session listening on ``listen`` (and linked to ``--connect`` routers, if any)."""
    acl = None if args.acl is None else Path(args.acl).read_text()
    user, password = _login(args)
    links = tuple(c for c in (args.connect or ()) if not c.startswith("rerun"))
    extra = (("id", json.dumps(args.zid)),) if args.zid else ()
    return BusConfig(connect=links, listen=listen, mode="router", lease_ms=args.lease_ms,
                     auth_dictionary=args.auth_dictionary, access_control=acl, user=user, password=password,
                     tls_ca=args.tls_ca, tls_certificate=args.tls_certificate, tls_key=args.tls_key,
                     tls_client_certificate=args.tls_client_certificate,
                     tls_client_key=args.tls_client_key, extra=extra)


# --- each process: its options and its entry point ---------------------------------------------


def _router_process_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT", help=f"default {DEFAULT_ENDPOINT}")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="another host's router to link with (repeatable)")
    _client_options(p, "CA that signed the other routers' certificate")
    _router_options(p)


def _run_router(args: argparse.Namespace) -> int:
    from services.router import serve_router

    return serve_router(router_config(args, tuple(args.listen or (DEFAULT_ENDPOINT,))))


def _medium_options(p: argparse.ArgumentParser) -> None:
    _member_options(p)
    add_scenario_options(p, positional=False)
    p.add_argument("--wait-for", default="", help="comma-separated services to wait for before tick 0")
    p.add_argument("--ack-from", default="",
                   help="comma-separated consumers whose acknowledgement of the end of the run to wait for")
    p.add_argument("--listen", default=None, metavar="ENDPOINT",
                   help="host the router in the medium's own session, listening here (instead of --connect)")
    _router_options(p)
    p.add_argument("--realtime", type=pace, default=None, metavar="FACTOR")
    p.add_argument("--start-timeout", type=float, default=60.0, help="seconds to wait for every member")


def _run_medium(args: argparse.Namespace) -> int:
    from services.medium import run_medium

    scenario = load_scenario(args.scenario, args.overrides)
    wait_for = tuple(s for s in args.wait_for.split(",") if s)
    config = router_config(args, (args.listen,)) if args.listen else bus_config(args)
    ack_from = tuple(s for s in args.ack_from.split(",") if s)
    return run_medium(scenario, args.run, config, wait_for, args.realtime, args.start_timeout, ack_from)


def _robot_options(p: argparse.ArgumentParser) -> None:
    _member_options(p)
    p.add_argument("--id", required=True, help="the robot's id in the scenario")


def _run_robot(args: argparse.Namespace) -> int:
    from services.robot import run_robot

    return run_robot(args.run, args.id, bus_config(args))


def _recorder_options(p: argparse.ArgumentParser) -> None:
    _member_options(p)
    p.add_argument("--output", required=True, help="the .rrd file, in place once the recording is complete")
    p.add_argument("--partial", default=None, metavar="PATH",
                   help="write the recording here and move it over --output once complete (same directory; the "
                        "launcher passes its run's partial file, swarm.runtime.outputs.partial_path)")
    p.add_argument("--dt-s", type=float, required=True, help="tick length, for the sim_time timeline")
    p.add_argument("--connect-viewer", default=None, metavar="URL", help="a Rerun viewer's gRPC URL")
    p.add_argument("--rssi-robot", default=None, metavar="ID",
                   help="the robot whose inboxes it records as RSSI (default: the first agent of the first truth)")
    p.add_argument("--radio-model", default="webots", choices=("webots", "log-distance"),
                   help="the scenario's radio.model: RSSI is plotted in dB of its linear power, or in its dBm")


def _run_recorder(args: argparse.Namespace) -> int:
    from services.recorder import run_recorder

    viewers = split_connect(args)[1] + ([args.connect_viewer] if args.connect_viewer else [])
    code = run_recorder(args.run, bus_config(args), args.partial or args.output, args.dt_s, viewers, args.rssi_robot,
                        args.radio_model)
    if args.partial and Path(args.partial).exists():  # ended and flushed: complete (a killed one never gets here)
        os.replace(args.partial, args.output)
    return code


@dataclass(frozen=True)
class Process:
    """One process of a run: its help line, the options it takes, and its entry point (parsed
    options -> exit code; the process's module is imported only when it runs)."""

    help: str
    options: Callable[[argparse.ArgumentParser], None]
    main: Callable[[argparse.Namespace], int]


PROCESSES: dict[str, Process] = {
    "router": Process("run the Zenoh router", _router_process_options, _run_router),
    "medium": Process("run the radio-medium service", _medium_options, _run_medium),
    "robot": Process("run one robot", _robot_options, _run_robot),
    "recorder": Process("record a run to .rrd (--connect rerun+http://... also streams to a viewer)",
                        _recorder_options, _run_recorder),
}


def add_process_parsers(sub: argparse._SubParsersAction) -> None:
    """A subcommand per process of :data:`PROCESSES`."""
    for name, process in PROCESSES.items():
        process.options(sub.add_parser(name, help=process.help))


def run(args: argparse.Namespace) -> int:
    """Run the process ``args.command`` names; a bad scenario is a usage error."""
    try:
        return PROCESSES[args.command].main(args)
    except ScenarioError as exc:
        print(f"swarm: error: {exc}", file=sys.stderr)
        return ExitCode.USAGE


def main(argv: list[str]) -> int:
    """Parse a process's command line (``robot --run R --id r1 ...``) and run it."""
    parser = argparse.ArgumentParser(prog="swarm", description="one process of a swarm run")
    add_process_parsers(parser.add_subparsers(dest="command", required=True))
    return run(parser.parse_args(argv))
