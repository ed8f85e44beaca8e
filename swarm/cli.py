"""The ``swarm`` command line: argparse at the edge, everything else in typed functions.

    swarm launch [SCENARIO] [--record PATH] [--summary PATH] [--set key=value ...] [--insecure] [--router ENDPOINT]
    swarm batch [SCENARIO] [--set key=value ...] [--json PATH]
    swarm report SESSION.rrd [--json PATH] [--png PATH]

and the processes a launch starts (:mod:`swarm.processes` holds their options and entry points):

    swarm router --listen ENDPOINT
    swarm medium --run RUN --connect ENDPOINT [--scenario PATH] [--set ...] [--realtime F]
    swarm robot --run RUN --connect ENDPOINT --id ID
    swarm recorder --run RUN --connect ENDPOINT --output PATH [--partial PATH] --dt-s DT [--rssi-robot ID]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading

from swarm import processes
from swarm.core.scenario import ScenarioError, load_scenario
from swarm.runtime.exits import ExitCode
from swarm.runtime.process import OutputPathError, output_path


def _launch_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("launch", help="run a multi-process swarm and record it")
    processes.add_scenario_options(p, positional=True)
    # Output paths are checked as arguments: before a viewer opens or anything runs.
    p.add_argument("--record", default="session.rrd", type=output_path,
                   help="the .rrd file to write (default session.rrd); a file already there is replaced only once "
                        "this run's is complete, and a path another live run is writing is refused (exit 2, naming it)")
    p.add_argument("--summary", default=None, type=output_path,
                   help="write the run's summary JSON here (whole or not at all; refused like --record while "
                        "another live run holds it)")
    p.add_argument("--realtime", type=processes.pace, default=None, metavar="FACTOR",
                   help="pace sim time to FACTOR x wall time")
    p.add_argument("--connect-viewer", default=None, metavar="URL", help="also stream to a Rerun viewer at URL")
    p.add_argument("--viewer", action="store_true",
                   help="open a live Rerun viewer (where a display exists; else say how to connect one)")
    p.add_argument("--transport", choices=("router", "embedded"), default="router",
                   help="a separate router process (default), or the medium hosting the router")
    p.add_argument("--hosts", default=None, metavar="HOSTS.toml",
                   help="place processes on hosts (shell prefixes such as 'ip netns exec NAME' or 'ssh HOST')")
    p.add_argument("--router", default=None, metavar="ENDPOINT",
                   help="join the router already running at ENDPOINT (e.g. tcp/127.0.0.1:7447) instead of "
                        "starting one: runs sharing a router are kept apart by their keys (swarm/<run>/...); "
                        "a plain router, so only with --insecure, and not with --hosts or --transport embedded")
    p.add_argument("--insecure", action="store_true",
                   help="run without authentication, access control or TLS (security is on by default): any "
                        "process that reaches the router can then join, read, stop or stall the run (a warning says so)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swarm", description="RSSI global localization for robot swarms over Zenoh")
    parser.add_argument("--exit-with-stdin", action="store_true",
                        help="stop (as on SIGTERM) when standard input closes: how a launcher reaches a "
                             "process behind ssh, where its signals stop at the local client")
    sub = parser.add_subparsers(dest="command", required=True)
    _launch_parser(sub)

    p = sub.add_parser("batch", help="run a scenario in the in-process batch simulator")
    processes.add_scenario_options(p, positional=True)
    p.add_argument("--json", default=None, type=output_path, help="write the fixes as JSON here")

    processes.add_process_parsers(sub)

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
    if args.command == "launch" and args.router and (args.hosts or args.transport == "embedded"):
        parser.error("--router joins one running router: not with --hosts or --transport embedded")
    if args.command in processes.PROCESSES:
        return processes.run(args)
    try:
        if args.command == "launch":
            return _launch(args)
        if args.command == "batch":
            return _batch(args)
        return _report(args)
    except (ScenarioError, OutputPathError) as exc:
        print(f"swarm: error: {exc}", file=sys.stderr)
        return ExitCode.USAGE


def _launch(args) -> int:
    from services.launcher import launch, spawn_viewer

    viewer_url = args.connect_viewer
    if args.viewer and viewer_url is None:
        viewer_url = spawn_viewer()
    return launch(args.scenario, tuple(args.overrides), args.record, args.summary, args.realtime,
                  viewer_url, args.transport, args.hosts, router=args.router, insecure=args.insecure)


def _batch(args) -> int:
    from swarm.core.evaluate import format_table, per_robot_table
    from swarm.core.sim import run_batch

    scenario = load_scenario(args.scenario, args.overrides)
    result = run_batch(scenario)
    print(format_table(per_robot_table(result.fixes)) if result.fixes else "swarm: no robot published a pose")
    for robot, text in result.failed.items():
        print(f"swarm: robot {robot}'s program failed:\n{text.rstrip()}", file=sys.stderr)
    for robot, counts in result.refused.items():
        print(f"swarm: robot {robot}: actions refused: {', '.join(f'{k} {n}' for k, n in sorted(counts.items()))}")
    if result.links:
        heard = sum(result.links.values())
        print(f"swarm: {heard} data messages delivered over {len(result.links)} links")
    print(f"swarm: batch {'finished' if result.completed else 'stopped at max_ticks'} after {result.ticks} ticks")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"seed": scenario.seed, "ticks": result.ticks, "fixes": [r.to_dict() for r in result.fixes],
                       "failed": result.failed, "refused": result.refused,
                       "links": [[s, r, n] for (s, r), n in sorted(result.links.items())]}, f, indent=2)
    if result.failed:  # as swarm launch: a crashed robot fails the run
        return ExitCode.FAILED
    return ExitCode.OK if result.completed else ExitCode.INCOMPLETE  # as swarm launch


def _report(args) -> int:
    from services.report import ReportError, report

    try:
        return report(args.session, args.json, args.png)
    except ReportError as exc:
        print(f"swarm: error: {exc}", file=sys.stderr)
        return ExitCode.FAILED


if __name__ == "__main__":
    raise SystemExit(main())
