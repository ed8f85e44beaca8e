"""Finishing the file: ``rerun rrd optimize`` compacts a footer-less ``.rrd`` and writes its footer.

The file is written without rerun's footer (a manifest of every chunk, which rerun-sdk keeps in
memory until the file closes: the recorder grew ~0.35 MiB/s at 16 robots) and finalized at the
end, within :data:`FINALIZE_TIMEOUT_S`. A session it cannot finalize in time stays a valid,
footer-less .rrd. This runs the rerun command-line binary; it does not import rerun.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import subprocess
from pathlib import Path

from swarm.runtime.process import die_with_parent

FINALIZE_TIMEOUT_S = 60.0


def rerun_executable() -> str:
    """The rerun command-line binary itself: the one rerun-sdk ships (``rerun_cli/rerun``), else
    ``rerun`` on the PATH (the ``rerun`` script is a Python wrapper that runs it as a child)."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        shipped = Path(spec.origin).with_name("rerun")
        if shipped.exists():
            return str(shipped)
    return "rerun"


def finalize_recording(output: str, log, timeout_s: float = FINALIZE_TIMEOUT_S) -> bool:
    """Compact ``output``'s chunks and give it its footer (``rerun rrd optimize``, written aside
    and moved over ``output`` only when complete); False, with a warning, if that failed."""
    path = Path(output)
    aside = path.with_name(f"{path.stem}.finalizing.rrd")
    command = [rerun_executable(), "rrd", "optimize", str(path), "-o", str(aside)]
    try:
        # Dies with the recorder; a timeout kills the optimizer itself (not a wrapper around it).
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s,
                              preexec_fn=functools.partial(die_with_parent, os.getpid()))
        if done.returncode == 0:
            os.replace(aside, path)
            log.info("finalized %s: chunks compacted, footer written", output)
            return True
        failure = (done.stderr.strip().splitlines() or [f"exit code {done.returncode}"])[-1]
    except (OSError, subprocess.TimeoutExpired) as exc:
        failure = str(exc)
    aside.unlink(missing_ok=True)
    log.warning("left %s without its footer (%s); `rerun rrd optimize` can add it", output, failure)
    return False
