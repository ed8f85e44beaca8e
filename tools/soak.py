"""Soak run: a swarm of N robot processes for many ticks; memory must stay flat, no tick lost.

Runs 3 beacons + N - 3 agents (random moves, the paper protocol, fixes enough to outlast the
run) for ``--ticks`` ticks, samples every process's RSS once the swarm is up, again after a
warm-up (the first ``WARMUP`` of the ticks: the recorder's first truth, blueprint and rerun's
buffers), and at the end; memory is flat when the end is within ``FLAT`` of the post-warm-up
sample (both samples are printed). It checks the medium ran every tick (lockstep: a lost tick would stall or skip it) and
every fix of every agent was scored. Prints a line per process and the verdict.

    python tools/soak.py [--n 16] [--ticks 20000] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_runtime import rss_mib, scenario_toml  # noqa: E402
from services.launcher import Launcher  # noqa: E402
from swarm.runtime.exits import ExitCode  # noqa: E402
from swarm.runtime.process import output_path  # noqa: E402

#: RSS may grow by at most this fraction (plus a MiB of slack) between start and end to count as flat.
FLAT = 0.05
#: The fraction of the ticks run before the start sample.
WARMUP = 0.1
MEMORY_VERDICT = {True: "flat", False: "GREW", None: "not judged (the run ended before its warm-up was sampled)"}


def soak(n: int, ticks: int, workdir: Path) -> dict:
    path = workdir / f"soak-{n}.toml"
    path.write_text(scenario_toml(n, ticks).replace('mode = "static"', 'mode = "random"'))
    launcher = Launcher(path, record=workdir / "soak.rrd", transport="embedded", log_dir=workdir / "logs")
    try:
        launcher.start(timeout_s=120)
        pids = {name: child.process.pid for name, child in launcher.children.items()}
        up = {name: rss_mib(pid) for name, pid in pids.items()}
        start: dict[str, float] = {}

        def after_warmup(running: Launcher) -> None:
            # Sampled while it still runs: a short run's first progress may be its end.
            if not start and not running.finished and running.progress.tick >= WARMUP * ticks:
                start.update({name: rss_mib(pid) for name, pid in pids.items()})

        ok = launcher.wait_finished(timeout_s=3600, on_progress=after_warmup)
        end = {name: rss_mib(pid) for name, pid in pids.items()}
    finally:
        code = launcher.stop()
    judged = bool(start)  # else the run was too short to sample after its warm-up
    start = start or up
    summary = launcher.summary()
    timing = summary["timing"]
    counted = launcher.progress.fixes
    scored = {rid: launcher.scorer.scored(rid) for rid in counted}
    rows = [{"process": name, "rss_up_mib": up[name], "rss_start_mib": start[name], "rss_end_mib": end[name],
             "flat": end[name] <= start[name] * (1 + FLAT) + 1.0 if judged else None} for name in pids]
    return {
        "n": n, "ticks_requested": ticks, "ticks_run": timing.get("ticks"), "wall_s": timing.get("wall_s"),
        # Its agents never finish (fixes = 1000000): the tick budget ends the run, "incomplete".
        "ticks_per_s": timing.get("ticks_per_s"), "ended": ok, "state": summary["state"],
        "exit_code": code, "fixes_counted": sum(counted.values()), "fixes_scored": sum(scored.values()),
        "rejections": summary["rejections"], "processes": rows,
        "memory_flat": all(r["flat"] for r in rows) if judged else None,  # None: too short to judge
        "no_tick_lost": timing.get("ticks") == ticks and scored == counted,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=16)
    parser.add_argument("--ticks", type=int, default=20_000)
    parser.add_argument("--json", default=None, type=output_path)
    args = parser.parse_args(argv)
    if args.n < 4 or args.ticks < 1:
        parser.error(f"needs --n >= 4 (3 beacons and an agent) and --ticks >= 1, got {args.n} and {args.ticks}")
    result = soak(args.n, args.ticks, Path(tempfile.mkdtemp(prefix="soak-")))
    for row in result["processes"]:
        print(f"{row['process']:<10} RSS {row['rss_up_mib']:6.1f} up, {row['rss_start_mib']:6.1f} after warm-up "
              f"-> {row['rss_end_mib']:6.1f} MiB at the end"
              f"{'  GREW' if row['flat'] is False else ''}")
    print(f"soak: {result['n']} robots, {result['ticks_run']}/{result['ticks_requested']} ticks in "
          f"{result['wall_s']:.0f} s ({result['ticks_per_s']:.0f} ticks/s); fixes scored "
          f"{result['fixes_scored']}/{result['fixes_counted']}; rejections {result['rejections'] or 'none'}; "
          f"memory {MEMORY_VERDICT[result['memory_flat']]}; {'no tick lost' if result['no_tick_lost'] else 'TICKS LOST'}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    ran_out = result["ended"] and result["state"] == "incomplete" and result["exit_code"] == ExitCode.INCOMPLETE
    return 0 if result["memory_flat"] is not False and result["no_tick_lost"] and ran_out else 1


if __name__ == "__main__":
    raise SystemExit(main())
