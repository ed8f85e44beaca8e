"""Exit codes: one number, one meaning, for every process of a run and for the launcher.

The launcher reads its children's codes and the summary lists them, so two processes must
never give one number two meanings. ``swarm launch`` itself ends with OK, FAILED, USAGE,
INCOMPLETE or INTERRUPTED; the other codes name why one process of the run stopped.
"""

from __future__ import annotations

from enum import IntEnum, unique


@unique
class ExitCode(IntEnum):
    """Why a process ended. Codes 0-3 and 130 are also the launcher's own."""

    #: Done: every agent made its fixes (launcher), or the process did its part and stopped.
    OK = 0
    #: A process of the run died, or ``swarm report`` found nothing to read.
    FAILED = 1
    #: Bad usage: a scenario, an option or an output path. Nothing was started.
    USAGE = 2
    #: ``max_ticks`` ended the run before every agent was done.
    INCOMPLETE = 3
    #: A robot never got its spec from the medium.
    NO_SPEC = 4
    #: A robot lost the medium for longer than its grace period.
    MEDIUM_LOST = 5
    #: A Zenoh session could not be opened or declared.
    BUS = 6
    #: A robot's program raised; its traceback is in the robot's log.
    PROGRAM_FAILED = 7
    #: The medium gave up waiting for the run's robots to join.
    START_TIMEOUT = 8
    #: A stopping process did not exit within its grace period and its watchdog ended it.
    WATCHDOG = 9
    #: Stopped by Ctrl-C (128 + SIGINT, as a shell reports it).
    INTERRUPTED = 130
