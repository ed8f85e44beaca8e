"""A run's output files: the recording and the summary, claimed before anything starts.

:class:`RunOutputs` claims both paths for the run (:func:`swarm.runtime.outputs.claim_output`:
a second run aimed at a path a live run holds is refused, naming that run, before it starts
anything). The recorder writes the recording to the run's partial file beside it
(:func:`swarm.runtime.outputs.partial_path`, the recorder's ``--partial``) and moves it over the
target once complete. At the end of the run the launcher looks (:meth:`RunOutputs.place_recording`):

- ``complete``: the recorder moved its file into place;
- ``unfinalized``: the recorder ended without doing so (it was killed, or its watchdog cut it
  short), so the launcher moves the partial file into place itself: a valid ``.rrd`` without
  its footer (``rerun rrd optimize`` adds one);
- ``none``: nothing was recorded; a file already at the path is left as it was.

An existing file at either path is thus replaced only when, and once, this run's file is
complete; the summary is written through :func:`swarm.runtime.outputs.write_atomically`, so a
reader of it sees the old summary or all of the new one. Each path is given up once its file
is in place (or when the launcher's process ends, however it ends).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from swarm.runtime.outputs import OutputClaim, OutputInUseError, claim_output, partial_path, write_atomically
from swarm.runtime.process import OutputPathError

#: What :meth:`RunOutputs.place_recording` found (module docstring), and what the summary says.
RECORDING_STATES = ("pending", "complete", "unfinalized", "none")


def _identity(path: Path) -> tuple[int, int] | None:
    """What tells one file at ``path`` from the next (inode, modification time), None for none."""
    try:
        stat = path.stat()
    except FileNotFoundError:
        return None
    return stat.st_ino, stat.st_mtime_ns


class RunOutputs:
    """Run ``run_id``'s recording at ``record`` and its summary at ``summary`` (or none), both
    claimed from construction on; raises :class:`OutputInUseError` when a live run holds one."""

    def __init__(self, record: Path, summary: Path | None, run_id: str) -> None:
        if summary is not None and summary == record:
            raise OutputPathError(f"--summary {summary}: it is the --record file too")
        self.record, self.summary = record, summary
        self.partial = partial_path(record, run_id)
        self.recording = "pending"
        self._claims: dict[Path, OutputClaim] = {}
        try:
            self._claims[record] = claim_output(record, run_id, "--record")
            if summary is not None:
                self._claims[summary] = claim_output(summary, run_id, "--summary")
        except OutputInUseError:
            self.release()
            raise
        self._before = _identity(record)  # the file already there, which a run may never replace by halves

    def place_recording(self) -> str:
        """Once the recorder has stopped: move its partial file into place if it did not, note
        which (:data:`RECORDING_STATES`), and give the recording's path up. Idempotent."""
        if self.recording == "pending":
            if self.partial.exists():
                os.replace(self.partial, self.record)
                self.recording = "unfinalized"
            elif _identity(self.record) not in (None, self._before):
                self.recording = "complete"
            else:
                self.recording = "none"
            self._release(self.record)
        return self.recording

    @property
    def recording_text(self) -> str:
        """What became of the recording, for the launcher's last line."""
        return {
            "complete": f"recorded {self.record}",
            "unfinalized": f"the recorder did not finish {self.record}: moved what it wrote into place "
                           "(a valid .rrd without its footer; `rerun rrd optimize` adds one)",
            "none": f"no recording at {self.record}" + (" (the file there is an older run's)" if self._before else ""),
        }.get(self.recording, f"recording to {self.record}")

    def write_summary(self, summary: dict) -> None:
        """Write ``summary`` (if the run has a summary path) whole or not at all, then give up
        every path the run still holds."""
        if self.summary is not None:
            write_atomically(self.summary, json.dumps(summary, indent=2))
        self.release()

    def release(self) -> None:
        """Give up every path still held (idempotent)."""
        for path in list(self._claims):
            self._release(path)

    def _release(self, path: Path) -> None:
        claim = self._claims.pop(path, None)
        if claim is not None:
            claim.release()
