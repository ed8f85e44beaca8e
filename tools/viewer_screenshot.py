"""A screenshot of a session in the real (native) Rerun viewer, on a machine without a display.

    python tools/viewer_screenshot.py SESSION.rrd OUT.png [--at SECONDS] [--timeout SECONDS]

It starts a virtual X display (Xvfb), runs the native viewer on it with a CPU Vulkan driver
(Mesa's lavapipe), waits until the recording is loaded and drawn, captures the screen
(:data:`SCREEN_PX`, ImageMagick's ``import``) and stops everything it started.

Prerequisites (Debian/Ubuntu): ``apt-get install xvfb mesa-vulkan-drivers imagemagick``;
:func:`missing_prerequisites` names what is absent. Why each setting:

- ``Xvfb -extension Composite``: with Composite the viewer's window gets a 32-bit visual whose
  captures are all black;
- ``WGPU_BACKEND=vulkan`` with ``VK_ICD_FILENAMES`` naming lavapipe's ICD: the viewer renders on
  the CPU (its OpenGL backend cannot render to the texture formats the viewer needs);
- an empty ``XDG_DATA_HOME``: the viewer saves its layouts there, and a saved layout would win
  over the recording's blueprint; ``XDG_RUNTIME_DIR`` (mode 0700) for its sockets.

A recording whose blueprint does not say otherwise plays from its start, at about real time or
slower on a CPU renderer (the project's blueprint opens a session at its end), so the capture
waits until the drawing has settled: :data:`STABLE_CAPTURES` consecutive captures alike (the
time panel's cursor moves while it plays). ``--at SECONDS`` shows the session as it was at that simulated time: the viewer is given
its part up to then (``rerun rrd split`` on ``sim_time``, which keeps the blueprint).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from services.recorder import rerun_executable  # noqa: E402

#: The virtual screen, pixels; the viewer's window fills it.
SCREEN_PX = (1600, 1000)
LAVAPIPE_ICD = Path("/usr/share/vulkan/icd.d/lvp_icd.x86_64.json")
#: Capture every this many seconds while waiting.
POLL_S = 2.0
#: Playback has stopped when this many consecutive captures are identical.
STABLE_CAPTURES = 3
#: Without a finished capture by then, give up, seconds.
TIMEOUT_S = 240.0


class ScreenshotError(Exception):
    """The viewer could not be started or did not draw the recording in time."""


def missing_prerequisites() -> list[str]:
    """What this machine lacks to take a screenshot (empty when it has everything)."""
    missing = [f"{tool} (apt-get install {package})" for tool, package in
               (("Xvfb", "xvfb"), ("import", "imagemagick"), ("convert", "imagemagick")) if shutil.which(tool) is None]
    if not LAVAPIPE_ICD.exists():
        missing.append(f"{LAVAPIPE_ICD} (apt-get install mesa-vulkan-drivers)")
    return missing


def start_display(workdir: Path) -> tuple[subprocess.Popen, str]:
    """Xvfb on a free display number, which it reports once it accepts clients."""
    read_end, write_end = os.pipe()
    command = ["Xvfb", "-displayfd", str(write_end), "-screen", "0", f"{SCREEN_PX[0]}x{SCREEN_PX[1]}x24",
               "-nolisten", "tcp", "-extension", "Composite"]
    with open(workdir / "xvfb.log", "wb") as log:
        xvfb = subprocess.Popen(command, pass_fds=(write_end,), stdout=log, stderr=log, start_new_session=True)
    os.close(write_end)
    with os.fdopen(read_end) as reader:
        number = reader.readline().strip()  # written when the display is ready; empty if Xvfb died
    if not number:
        stop(xvfb)
        raise ScreenshotError(f"Xvfb did not start: {(workdir / 'xvfb.log').read_text()[-400:]}")
    return xvfb, f":{number}"


def viewer_environment(display: str, workdir: Path) -> dict[str, str]:
    runtime = workdir / "runtime"
    runtime.mkdir(mode=0o700)
    (workdir / "data").mkdir()
    env = dict(os.environ, DISPLAY=display, WGPU_BACKEND="vulkan", VK_ICD_FILENAMES=str(LAVAPIPE_ICD),
               XDG_DATA_HOME=str(workdir / "data"), XDG_CONFIG_HOME=str(workdir / "config"),
               XDG_CACHE_HOME=str(workdir / "cache"), XDG_RUNTIME_DIR=str(runtime))
    env.pop("WAYLAND_DISPLAY", None)
    return env


def start_viewer(session: Path, env: dict[str, str], workdir: Path) -> subprocess.Popen:
    """The native viewer on ``session``: a new one (never a running viewer's), without analytics
    or welcome screen, its window the size of the screen; in a process group of its own."""
    command = [rerun_executable(), "--new", "--hide-welcome-screen", "--window-size", f"{SCREEN_PX[0]}x{SCREEN_PX[1]}",
               str(session)]
    env = dict(env, RERUN_ANALYTICS="0")
    with open(workdir / "viewer.log", "wb") as log:
        return subprocess.Popen(command, env=env, stdout=log, stderr=log, start_new_session=True)


def capture(display: str, out: Path) -> bytes:
    """The whole screen into ``out`` (PNG); returns its raw pixels."""
    subprocess.run(["import", "-display", display, "-window", "root", str(out)], check=True,
                   capture_output=True, timeout=30)
    return subprocess.run(["convert", str(out), "rgb:-"], check=True, capture_output=True, timeout=30).stdout


def is_blank(pixels: bytes) -> bool:
    """One colour over (almost) the whole screen: nothing drawn yet, or a black capture."""
    sample = pixels[: len(pixels) - len(pixels) % 3 : 3 * 97]
    return len(set(sample)) <= 2


def cut_at(session: Path, at_s: float, workdir: Path) -> Path:
    """The part of ``session`` before ``at_s`` seconds of ``sim_time`` (and at it), with its
    blueprint: ``rerun rrd split`` writes ``<stem>_<start>__<end>.rrd`` for each part."""
    parts = workdir / "parts"
    parts.mkdir()
    split_ns = int(round(at_s * 1e9)) + 1
    done = subprocess.run([rerun_executable(), "rrd", "split", "-o", str(parts), "--timeline", "sim_time",
                           "-t", str(split_ns), "--recording-id", "cut", str(session)],
                          capture_output=True, text=True, timeout=120)
    files = sorted(parts.glob("*.rrd"))
    if done.returncode != 0 or len(files) != 2:
        raise ScreenshotError(f"cannot cut {session} at {at_s} s: {done.stderr.strip()[-300:]}")
    bounds = {f: f.stem[len(session.stem) + 1:].split("__") for f in files}
    first, second = files
    return first if bounds[first][1] == bounds[second][0] else second


def wait_for_drawing(viewer: subprocess.Popen, display: str, out: Path, timeout_s: float) -> None:
    """Capture until the viewer has drawn the recording and playback has stopped."""
    deadline = time.monotonic() + timeout_s
    digests: list[str] = []
    while time.monotonic() < deadline:
        if viewer.poll() is not None:
            raise ScreenshotError(f"the viewer exited ({viewer.returncode}) before drawing")
        pixels = capture(display, out)
        if not is_blank(pixels):
            digests = (digests + [hashlib.sha256(pixels).hexdigest()])[-STABLE_CAPTURES:]
            if len(digests) == STABLE_CAPTURES and len(set(digests)) == 1:
                return
        time.sleep(POLL_S)
    raise ScreenshotError(f"no stable drawing within {timeout_s:.0f} s (last capture in {out})")


def stop(process: subprocess.Popen) -> None:
    """End ``process`` and its process group (the viewer starts children), SIGKILL if it lingers."""
    if process.poll() is not None:
        return
    for sig, wait_s in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            return
        try:
            process.wait(wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


def screenshot(session: str | Path, out: str | Path, at_s: float | None = None, timeout_s: float = TIMEOUT_S) -> Path:
    """Save a :data:`SCREEN_PX` PNG of ``session`` in the native viewer (at ``at_s`` seconds of
    simulated time, else at its end) to ``out``; raises :class:`ScreenshotError`."""
    missing = missing_prerequisites()
    if missing:
        raise ScreenshotError("missing: " + ", ".join(missing))
    session, out = Path(session), Path(out)
    if not session.is_file():
        raise ScreenshotError(f"{session}: no such file")
    with tempfile.TemporaryDirectory(prefix="viewer-shot-") as tmp:
        workdir = Path(tmp)
        shown = session if at_s is None else cut_at(session, at_s, workdir)
        xvfb, display = start_display(workdir)
        viewer = None
        try:
            viewer = start_viewer(shown, viewer_environment(display, workdir), workdir)
            capture_path = workdir / "capture.png"
            wait_for_drawing(viewer, display, capture_path, timeout_s)
            shutil.copyfile(capture_path, out)
        finally:
            if viewer is not None:
                stop(viewer)
            stop(xvfb)
    return out


def exit_on_sigterm(signum, _frame) -> None:
    raise SystemExit(128 + signum)  # through screenshot()'s finally: the display and viewer stop


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGTERM, exit_on_sigterm)
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("session", help="a recorded .rrd")
    parser.add_argument("out", help="the PNG to write")
    parser.add_argument("--at", type=float, default=None, metavar="SECONDS", help="simulated time to show (default: the end)")
    parser.add_argument("--timeout", type=float, default=TIMEOUT_S, metavar="SECONDS")
    args = parser.parse_args(argv)
    try:
        path = screenshot(args.session, args.out, args.at, args.timeout)
    except ScreenshotError as exc:
        print(f"viewer_screenshot: {exc}", file=sys.stderr)
        return 1
    print(f"viewer_screenshot: wrote {path} ({SCREEN_PX[0]} x {SCREEN_PX[1]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
