"""The medium's run state: one enum and the transitions between its values.

::

    STARTING --every member's token--> RUNNING --run over, final status out--> SERVING
    RUNNING  --shutdown--> CUT_SHORT --final status out--> LEAVING
    SERVING  --shutdown--> LEAVING --acknowledged, and (hosting the router) everyone gone--> EXITING
    any state --signal--> SIGNALLED (RUNNING: the run is cut short, its final status goes out) --> EXITING
    STARTING --shutdown--> EXITING

A signal ends the process as soon as the final status is out; the launcher's shutdown lets it
wait for its consumers' acknowledgements and, when it hosts the router, for the others to leave
through it.
"""

from __future__ import annotations

from enum import Enum


class RunState(Enum):
    STARTING = "starting"  # waiting for every robot and awaited service to hold its token
    RUNNING = "running"  # ticking; at the end, waiting for the last fixes to be scored
    CUT_SHORT = "cut-short"  # the launcher's shutdown came during the run: it ends now
    SIGNALLED = "signalled"  # a signal came: out as soon as the final status is
    SERVING = "serving"  # the final status is out: serving liveliness and specs until shutdown
    LEAVING = "leaving"  # shutdown after the run: waiting for acknowledgements and departures
    EXITING = "exiting"

    @property
    def ticking(self) -> bool:
        """Whether the run goes on (ticks, or the wait for its last fixes)."""
        return self is RunState.RUNNING

    @property
    def run_over(self) -> bool:
        """Whether the final status is out (robots now leave because they were told to)."""
        return self in (RunState.SERVING, RunState.LEAVING, RunState.EXITING)

    def on_shutdown(self) -> "RunState":
        return {RunState.STARTING: RunState.EXITING, RunState.RUNNING: RunState.CUT_SHORT,
                RunState.SERVING: RunState.LEAVING}.get(self, self)

    def on_signal(self) -> "RunState":
        return RunState.EXITING if self in (RunState.STARTING, RunState.SERVING, RunState.LEAVING) else (
            self if self is RunState.EXITING else RunState.SIGNALLED)

    def on_started(self) -> "RunState":
        return RunState.RUNNING if self is RunState.STARTING else self

    def on_final_status(self) -> "RunState":
        """The run's end state was published."""
        return {RunState.RUNNING: RunState.SERVING, RunState.CUT_SHORT: RunState.LEAVING,
                RunState.SIGNALLED: RunState.EXITING}.get(self, self)

    def on_released(self) -> "RunState":
        """Every awaited consumer acknowledged (or went) and nobody needs the router any more."""
        return RunState.EXITING if self is RunState.LEAVING else self


def end_state(live_agents: set[str], done: set[str], tick: int, max_ticks: int) -> tuple[str, str]:
    """How a run that ends with ``tick`` ended, and why: ``finished`` (every live agent done),
    ``incomplete`` (``max_ticks`` came first) or ``aborted`` (no agent left to finish the job)."""
    state, detail = "finished", "every agent is done" if live_agents else "no agent left"
    if tick + 1 >= max_ticks and not live_agents <= done:
        state = "incomplete"
        detail = f"max_ticks {max_ticks} reached with {len(live_agents - done)} of {len(live_agents)} agents not done"
    if not live_agents:
        state = "aborted"  # nobody finished the job (or they were all told to stop)
    return state, detail
