"""Runtime benchmark: how many lockstep ticks per second a swarm of N processes sustains.

For each N it measures, side by side in one run on this machine:

- ``runtime``: the real swarm (3 beacons + N - 3 agents running the paper protocol, dt = 10 ms,
  recorder on) over ``--transport`` (default ``embedded``: the medium's session is the router),
  secured as every run is by default (per-process credentials, the generated access-control
  list; ``--insecure`` measures it without);
- ``insecure`` (with ``--compare-security``): the same swarm right after it, without
  authentication or access control, and the secure run's cost against it;
- ``program`` (with ``--program REF``): the same swarm right after it, every agent running the
  user's robot program ``REF`` (``path/file.py:Class`` or ``module:Class``), and its speed
  against the built-in agent's (``tools/programs/static_agent.py`` does what the built-in
  agent does here, on the public API);
- ``null``: N processes that only answer the tick (decode the Inbox, encode a Reply) over the
  same transport, driven by this process (with ``--transport router`` that is the naive one);
- ``naive``: the same null swarm through a separate router process (one put per robot per tick,
  the driver waiting for all N answers before the next tick): the plain lockstep pattern over
  Zenoh, the baseline to beat.

Figures: ticks per second, real-time factor (sim seconds per wall second), tick latency p50/p99
(inboxes sent -> every reply in), CPU seconds per robot-tick, RSS per robot process, and for the
runtime the start time (launch -> every process up), each robot's PSS (its share of pages it
shares with the other robots: they are forked by one spawner, see services/spawner.py) and the
medium's and the recorder's RSS; plus the ratios runtime/null and null/naive.
Timing figures belong here, never in tests (the machine is shared and noisy).

    python tools/bench_runtime.py [--quick | --max] [--insecure | --compare-security]
                                  [--program REF] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from swarm.wire import codec  # noqa: E402
from swarm.wire.bus import Bus, BusConfig  # noqa: E402
from swarm.wire.keys import Keys  # noqa: E402
from services.launcher import Launcher, free_port  # noqa: E402
from swarm.core.messages import Inbox, Reply  # noqa: E402
from swarm.core.plugins import absolute_reference  # noqa: E402
from swarm.runtime.process import Mailbox, output_path  # noqa: E402

DEFAULT_NS = (8, 16, 32, 64, 128)
QUICK_NS = (8, 16)
MAX_NS = DEFAULT_NS + (256,)
DT_S = 0.01
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def ticks_for(n: int) -> int:
    """Ticks per measurement: a few wall seconds at any N."""
    return max(150, 6000 // n)


def scenario_toml(n: int, ticks: int, seed: int = 1, program: str | None = None) -> str:
    """3 beacons on the 4 m triangle + n - 3 static agents spread over the arena, running the
    built-in agent or ``program``."""
    rng = np.random.default_rng(seed)
    lines = [
        f'name = "bench-{n}"', f"seed = {seed}", f"dt_s = {DT_S}", f"max_ticks = {ticks}", "channels = [1, 2, 3]",
        "[agent]", "fixes = 1000000", *([f"program = {json.dumps(program)}"] if program else []),
        "[agent.motion]", 'mode = "static"',
    ]
    for role, (x, y), ch in (("A", (0.0, 0.0), 1), ("B", (4.0, 0.0), 2), ("C", (2.0, 3.4641016151377544), 3)):
        lines += ["[[robots]]", f'id = "{role}"', f'role = "beacon-{role}"', f"position = [{x}, {y}, 0.0]", f"channel = {ch}"]
    for k in range(n - 3):
        x, y = rng.uniform([-1.0, -1.5], [5.0, 4.5])
        lines += ["[[robots]]", f'id = "r{k}"', 'role = "agent"', f"position = [{x:.3f}, {y:.3f}, 0.0]",
                  f"heading_deg = {rng.uniform(-180, 180):.1f}"]
    return "\n".join(lines) + "\n"


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a live process."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def _kib_field_mib(path: str, field: str) -> float:
    """A ``Name:  N kB`` line of a /proc file, in MiB (NaN when absent)."""
    for line in Path(path).read_text().splitlines():
        if line.startswith(field):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def rss_mib(pid: int) -> float:
    """Resident set size: every resident page mapped, shared ones included."""
    return _kib_field_mib(f"/proc/{pid}/status", "VmRSS:")


def pss_mib(pid: int) -> float:
    """Proportional set size: resident pages, each shared page divided among its sharers."""
    return _kib_field_mib(f"/proc/{pid}/smaps_rollup", "Pss:")


def measure_runtime(n: int, ticks: int, transport: str, workdir: Path, insecure: bool = False,
                    program: str | None = None) -> dict:
    """Run the real swarm (secured unless ``insecure``; its agents running ``program``, else the
    built-in agent); figures from the medium's timing and /proc of every process."""
    name = f"{n}-{transport}{'-insecure' if insecure else ''}{'-program' if program else ''}"
    path = workdir / f"bench-{name}.toml"
    path.write_text(scenario_toml(n, ticks, program=program))
    launcher = Launcher(path, record=workdir / f"bench-{name}.rrd", transport=transport, log_dir=workdir / f"logs-{name}",
                        insecure=insecure)
    try:
        began = time.monotonic()
        launcher.start(timeout_s=120)
        start_s = time.monotonic() - began
        robots = [c.process.pid for c in launcher.children.values() if c.kind == "robot"]
        cpu_start = sum(cpu_seconds(p) for p in robots)
        ok = launcher.wait_finished(timeout_s=600)
        cpu = sum(cpu_seconds(p) for p in robots) - cpu_start
        rss = [rss_mib(p) for p in robots]
        pss = [pss_mib(p) for p in robots]
        medium_rss = rss_mib(launcher.children["medium"].process.pid)
        recorder_rss = rss_mib(launcher.children["recorder"].process.pid)
    finally:
        launcher.stop()
    timing = launcher.progress.timing
    if not ok or not timing:
        raise RuntimeError(f"runtime N={n} did not finish: {launcher.progress.detail}; logs in {launcher.log_dir}")
    return {
        "n": n, "pattern": "program" if program else "insecure" if insecure else "runtime", "transport": transport,
        "secured": not insecure, **({"program": program} if program else {}),
        "ticks": timing["ticks"],
        "ticks_per_s": timing["ticks_per_s"], "rtf": timing["ticks_per_s"] * DT_S,
        "p50_ms": timing["p50_ms"], "p99_ms": timing["p99_ms"],
        "cpu_s_per_robot_tick": cpu / (n * timing["ticks"]),
        "rss_mib_robot": float(np.mean(rss)), "pss_mib_robot": float(np.mean(pss)),
        "rss_mib_medium": medium_rss, "rss_mib_recorder": recorder_rss, "start_s": start_s,
    }


def null_robot(run: str, robot: str, endpoint: str) -> int:
    """A process that only answers the tick: decode the Inbox, send back a Reply."""
    keys, mailbox = Keys(run), Mailbox()
    with Bus(BusConfig(connect=(endpoint,))) as bus:

        def answer(_key: str, payload: bytes) -> None:  # on Zenoh's thread, as the robot process does
            inbox = codec.decode_inbox(payload)
            bus.put(keys.reply(robot), codec.encode_reply(Reply(robot, inbox.tick)))

        bus.subscribe(keys.rx(robot), answer)
        bus.subscribe(keys.control, lambda _k, _p: mailbox.post("stop"))
        bus.declare_token(keys.alive("robot", robot))
        mailbox.take(600.0)
    return 0


def measure_null(n: int, ticks: int, pattern: str, workdir: Path, transport: str = "embedded") -> dict:
    """Drive N null robots from this process over ``transport``, as the runtime's; ``naive``
    goes through a separate router process whatever it is."""
    run = f"null{n}{pattern}"
    keys, mailbox = Keys(run), Mailbox()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    here = str(Path(__file__).resolve())
    children = []
    try:
        if pattern == "naive" or transport == "router":
            children.append(subprocess.Popen([sys.executable, "-m", "swarm.cli", "router", "--listen", endpoint],
                                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            config = BusConfig(connect=(endpoint,))
        else:  # embedded: the driver's session is the router, as the medium's is
            config = BusConfig(connect=(), listen=(endpoint,), mode="router")
        with Bus(config) as bus:
            alive = set()
            bus.subscribe(keys.reply("*"), lambda _k, p: mailbox.post("reply", p))
            bus.watch_liveliness(keys.alive("robot", "*"), lambda k, up: mailbox.post("alive", k, up))
            ids = [f"n{k}" for k in range(n)]
            for rid in ids:
                children.append(subprocess.Popen([sys.executable, here, "--null-robot", run, rid, endpoint],
                                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            deadline = time.monotonic() + 120
            while len(alive) < n:
                item = mailbox.take(1.0)
                if item and item[0] == "alive" and item[2]:
                    alive.add(item[1])
                if time.monotonic() > deadline:
                    raise RuntimeError(f"null swarm N={n}: only {len(alive)} robots up")
            pids = [c.pid for c in children[-n:]]
            cpu_start = sum(cpu_seconds(p) for p in pids)
            latencies = []
            start = time.monotonic()
            for tick in range(ticks):
                sent = time.perf_counter()
                for rid in ids:
                    bus.put(keys.rx(rid), codec.encode_inbox(Inbox(tick)))
                answered = 0
                while answered < n:
                    item = mailbox.take(10.0)
                    if item is None:
                        raise RuntimeError(f"null swarm N={n}: tick {tick} not answered")
                    if item[0] == "reply":
                        answered += 1
                latencies.append(time.perf_counter() - sent)
            wall = time.monotonic() - start
            cpu = sum(cpu_seconds(p) for p in pids) - cpu_start
            rss = [rss_mib(p) for p in pids]
            bus.put(keys.control, codec.encode_control("shutdown"))
    finally:
        for child in children:
            if child.poll() is None:
                child.terminate()
        for child in children:
            try:
                child.wait(5)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
    p50, p99 = np.percentile(latencies, [50, 99])
    return {
        "n": n, "pattern": pattern, "transport": "router" if pattern == "naive" or transport == "router" else "embedded",
        "ticks": ticks, "ticks_per_s": ticks / wall, "rtf": ticks / wall * DT_S,
        "p50_ms": 1e3 * float(p50), "p99_ms": 1e3 * float(p99), "cpu_s_per_robot_tick": cpu / (n * ticks),
        "rss_mib_robot": float(np.mean(rss)),
    }


def bench(
    ns, transport: str = "embedded", workdir: Path | None = None, out=sys.stdout, ticks: int | None = None,
    security: str = "on", program: str | None = None,
) -> list[dict]:
    """Measure every pattern at every N (``ticks`` each, by default :func:`ticks_for` N), the
    runtime secured (``security`` ``on``), not (``off``) or both one after the other
    (``compare``), and with ``program`` the same swarm running that program; returns the rows
    (and prints them as they come)."""
    workdir = workdir or Path(tempfile.mkdtemp(prefix="bench-runtime-"))
    rows = []
    for n in ns:
        count = ticks or ticks_for(n)
        runtime = measure_runtime(n, count, transport, workdir, insecure=security == "off")
        insecure = [measure_runtime(n, count, transport, workdir, insecure=True)] if security == "compare" else []
        users = [measure_runtime(n, count, transport, workdir, insecure=security == "off", program=program)] if program else []
        null, naive = measure_null(n, count, "null", workdir, transport), measure_null(n, count, "naive", workdir)
        for row in users:  # the user's program against the built-in agent, same swarm, same security
            row["program_speed"] = row["ticks_per_s"] / runtime["ticks_per_s"]
        for row in [runtime, *insecure, *users]:
            row["ratio_to_null"] = row["ticks_per_s"] / null["ticks_per_s"]
            row["ratio_to_naive"] = row["ticks_per_s"] / naive["ticks_per_s"]
        for row in insecure:  # what security costs: the secure run's time per tick over the insecure one's
            row["security_cost"] = row["ticks_per_s"] / runtime["ticks_per_s"] - 1.0
        null["ratio_to_naive"] = null["ticks_per_s"] / naive["ticks_per_s"]
        group = [runtime, *insecure, *users, null, naive]
        rows += group
        for row in group:
            print(format_row(row), file=out, flush=True)
    return rows


HEADER = (f"{'N':>4} {'pattern':<8} {'ticks/s':>8} {'RTF':>5} {'p50 ms':>7} {'p99 ms':>7} {'CPU us/rt':>9} "
          f"{'RSS MiB':>7} {'ratios':>28}")


def format_row(row: dict) -> str:
    ratio = ""
    if "ratio_to_null" in row:
        ratio = f"{row['ratio_to_null']:.2f} x null, {row['ratio_to_naive']:.2f} x naive"
    elif "ratio_to_naive" in row:
        ratio = f"{row['ratio_to_naive']:.2f} x naive"
    if "security_cost" in row:
        ratio += f"; security costs {100 * row['security_cost']:+.1f} % per tick"
    if "program_speed" in row:
        ratio += f"; {row['program_speed']:.2f} x the built-in agent's speed"
    extra = ""
    if row["pattern"] in ("runtime", "insecure", "program"):
        extra = (f"  ({'secured, ' if row['secured'] else 'no security, '}started in {row['start_s']:.1f} s; robot PSS {row['pss_mib_robot']:.1f} MiB; "
                 f"medium {row['rss_mib_medium']:.0f} MiB, recorder {row['rss_mib_recorder']:.0f} MiB)")
    return (f"{row['n']:>4} {row['pattern']:<8} {row['ticks_per_s']:>8.0f} {row['rtf']:>5.2f} {row['p50_ms']:>7.2f} "
            f"{row['p99_ms']:>7.2f} {1e6 * row['cpu_s_per_robot_tick']:>9.0f} {row['rss_mib_robot']:>7.1f} {ratio:>28}{extra}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--null-robot"]:
        return null_robot(*argv[1:4])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--quick", action="store_true", help=f"N = {QUICK_NS} only")
    group.add_argument("--max", action="store_true", help=f"N = {MAX_NS}")
    parser.add_argument("--n", type=int, action="append", help="measure these N instead (at least 4: 3 beacons and an agent)")
    parser.add_argument("--transport", choices=("router", "embedded"), default="embedded")
    security = parser.add_mutually_exclusive_group()
    security.add_argument("--insecure", action="store_true", help="measure the runtime without security")
    security.add_argument("--compare-security", action="store_true",
                          help="measure the runtime secured and then without security, at each N")
    parser.add_argument("--program", default=None, metavar="REF",
                        help="also run the swarm with every agent running this robot program (path/file.py:Class)")
    parser.add_argument("--json", default=None, type=output_path, help="write the rows as JSON here")
    args = parser.parse_args(argv)
    if args.n and min(args.n) < 4:
        parser.error(f"--n must be at least 4 (3 beacons and an agent), got {min(args.n)}")
    ns = args.n or (QUICK_NS if args.quick else MAX_NS if args.max else DEFAULT_NS)
    started = time.monotonic()
    mode = "compare" if args.compare_security else "off" if args.insecure else "on"
    print(f"bench_runtime: N = {list(ns)}, dt = {DT_S * 1e3:.0f} ms, {os.cpu_count()} cores; runtime transport "
          f"{args.transport}, security {dict(on='on', off='off', compare='on, then off')[mode]}")
    print(HEADER)
    program = absolute_reference(args.program, Path.cwd()) if args.program else None
    rows = bench(ns, args.transport, security=mode, program=program)
    print(f"bench_runtime: {time.monotonic() - started:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"dt_s": DT_S, "transport": args.transport, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
