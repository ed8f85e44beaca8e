"""``swarm launch``: one run from the terminal, with a progress line, a table and a verdict.

:func:`launch` runs a :class:`~services.launcher.run.Launcher` to its end and prints the
per-robot table and one line on how the run ended (and what became of the recording); a run
without security starts with a warning on stderr that says what it exposes. Ctrl-C (or SIGTERM)
stops every process in order and exits 130. :func:`spawn_viewer` opens a live Rerun viewer where there is a display.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from services.launcher.run import Launcher
from services.launcher.supervision import free_port
from swarm.core.evaluate import format_table
from swarm.runtime.exits import ExitCode


def spawn_viewer(out=sys.stdout) -> str | None:
    """Start a Rerun viewer where there is a display and return the URL to stream to; where
    there is none, say how to watch from elsewhere and return None (never wait for a window).
    """
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("swarm: no display here, so no viewer: run `rerun` where you have one and add "
              "--connect-viewer rerun+http://HOST:9876/proxy (or open the .rrd afterwards)", file=out)
        return None
    port = free_port()
    rerun = Path(sys.executable).with_name("rerun")
    subprocess.Popen([str(rerun), "--port", str(port)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL, start_new_session=True)  # the viewer outlives the run
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    print(f"swarm: streaming to a Rerun viewer at {url}", file=out)
    return url


class ProgressLine:
    """One progress line (fixes done / expected, tick), redrawn on a terminal and printed at
    most every 2 s otherwise; call it with the launcher as status arrives."""

    def __init__(self, stream=sys.stderr) -> None:
        self.stream = stream
        self.last = 0.0

    def __call__(self, launcher: Launcher) -> None:
        now = time.monotonic()
        tty = self.stream.isatty()
        if now - self.last < (0.2 if tty else 2.0):
            return
        self.last = now
        expected = "" if launcher.fixes_expected is None else f"/{launcher.fixes_expected}"
        text = f"[swarm {launcher.run_id}] tick {launcher.progress.tick:>7}  fixes {len(launcher.records)}{expected}"
        self.stream.write(("\r" + text) if tty else (text + "\n"))
        self.stream.flush()


def launch(
    scenario: str | None,
    overrides: tuple[str, ...],
    record: str,
    summary: str | None,
    realtime: float | None = None,
    viewer_url: str | None = None,
    transport: str = "router",
    hosts: str | None = None,
    out=sys.stdout,
    router: str | None = None,
    insecure: bool = False,
) -> int:
    """The ``swarm launch`` command; returns its exit code."""
    launcher = Launcher(scenario, overrides, record, summary, realtime=realtime, viewer_url=viewer_url,
                        transport=transport, hosts=hosts, router=router, insecure=insecure)
    if launcher.insecure_warning:
        print(f"swarm: warning: {launcher.insecure_warning}", file=sys.stderr, flush=True)
    interrupted: list[int] = []

    def on_signal(signum, _frame):
        interrupted.append(signum)
        raise KeyboardInterrupt

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    code = ExitCode.FAILED
    try:
        launcher.start(announce=lambda: _announce(launcher, out))
        ok = launcher.wait_finished(on_progress=ProgressLine())
        if sys.stderr.isatty():
            sys.stderr.write("\n")
        failed = None if ok else launcher.infrastructure_failure()
        if failed:
            print(f"swarm: {failed['name']} died (exit code {failed['exit_code']}); the run cannot go on", file=out)
    except KeyboardInterrupt:
        print(f"\nswarm: interrupted by signal {interrupted[0] if interrupted else signal.SIGINT}; stopping", file=out)
    except (TimeoutError, RuntimeError) as exc:
        print(f"swarm: {exc}", file=out)
    finally:
        for s in (signal.SIGINT, signal.SIGTERM):  # a second Ctrl-C must not cut the shutdown short
            signal.signal(s, signal.SIG_IGN)
        code = launcher.stop()
        summary_data = launcher.write_summary()
        for s, handler in previous.items():
            signal.signal(s, handler)
    _print_outcome(launcher, summary_data, out)
    return ExitCode.INTERRUPTED if interrupted else code


def _announce(launcher: Launcher, out) -> None:
    """The first line: the run's id and endpoint (``swarm: run ID on ENDPOINT: ...``), and what runs."""
    services = ", ".join(s.name for s in launcher.plan.processes if s.kind != "robot")
    joined = f" (joined router {launcher.endpoint})" if launcher.request.router else ""
    print(f"swarm: run {launcher.run_id} on {launcher.endpoint}: {launcher.scenario.name}, "
          f"{len(launcher.scenario.robots)} robots + {services}{joined}; logs in {launcher.log_dir}", file=out, flush=True)


def _print_outcome(launcher: Launcher, summary: dict, out) -> None:
    """The per-robot table, how the run ended, and each process that crashed, with its log."""
    # A swarm of programs that publish no pose (a relay) has no table to show.
    print(format_table(summary["per_robot"]) if summary["per_robot"] else "swarm: no robot published a pose", file=out)
    why = f" ({summary['detail']})" if summary["state"] != "finished" and summary.get("detail") else ""
    print(f"swarm: {summary['state']}{why} after {summary['ticks']} ticks ({summary['sim_time_s']:.2f} s sim) "
          f"in {summary['wall_time_s']:.1f} s wall; {len(launcher.children)} processes; "
          f"{launcher.outputs.recording_text}", file=out)
    if summary["message_links"]:
        heard = sum(link["messages"] for link in summary["message_links"])
        print(f"swarm: {heard} data messages delivered over {len(summary['message_links'])} links", file=out)
    for crash in launcher.crashed:
        child = launcher.children.get(crash["name"])
        pid, log = (child.process.pid, child.log_path) if child else (None, launcher.log_dir / f"{crash['name']}.log")
        print(f"swarm: {crash['kind']} {crash['name']} (pid {pid}) exited with code {crash['exit_code']}; log: {log}", file=out)
