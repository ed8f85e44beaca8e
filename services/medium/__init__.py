"""The radio-medium service: owns ground truth and the sim clock, runs the lockstep ticks.

Per tick ``k``: send every live robot its Inbox, wait until every live robot's reply for ``k``
(and the bursts it announced) is in, score the fixes the replies counted against the truth of
``k``, then :meth:`swarm.core.world.World.step` computes the deliveries and motion. A robot
whose last reply committed to the same actions up to a later tick (``Reply.until``) is not
asked before then: its inboxes are kept and sent in one batch when its answer is due, which is
what lets many robot processes keep up (a beacon answers once, an agent once per averaging or
per segment). Membership comes from liveliness tokens: a robot whose token goes (killed, or
hung past its lease) is dropped and the run goes on. The run ends when every live agent replies
done (or at ``max_ticks``); once every fix counted is scored and published the medium announces
``finished`` (``incomplete`` at ``max_ticks`` with agents not done) and serves until the
launcher's shutdown and its consumers' acknowledgements (swarm.wire.protocol).

The parts, one responsibility each:

- :mod:`~services.medium.state`: the run state (:class:`RunState`) and its transitions;
- :mod:`~services.medium.membership`: liveliness, the grace period, beacon roles;
- :mod:`~services.medium.answers`: replies and bursts, checked and filed per tick;
- :mod:`~services.medium.delivery`: inboxes out, batches under commitments, resends;
- :mod:`~services.medium.scoring`: each fix joined with its truth once;
- :mod:`~services.medium.pacing`: latencies, real-time pacing, progress cadence;
- :mod:`~services.medium.medium`: the :class:`Medium` that wires them to the bus.
"""

from __future__ import annotations

from swarm.core.scenario import Scenario
from swarm.runtime.exits import ExitCode
from swarm.runtime.process import setup_logging, stop_on_signals
from swarm.wire.bus import BusConfig, open_bus

from services.medium.medium import TRUTH_EVERY, Medium
from services.medium.state import RunState

__all__ = ["TRUTH_EVERY", "Medium", "RunState", "run_medium"]


def run_medium(
    scenario: Scenario,
    run: str,
    bus_config: BusConfig,
    wait_for: tuple[str, ...] = (),
    realtime: float | None = None,
    start_timeout_s: float = 60.0,
    ack_from: tuple[str, ...] = (),
) -> int:
    """Run the medium of ``scenario`` for run ``run``; returns the exit code."""
    bus = open_bus(bus_config, setup_logging("medium"))
    if bus is None:
        return ExitCode.BUS
    with bus:
        medium = Medium(scenario, run, bus, wait_for, realtime, ack_from)
        stop_on_signals(medium.mailbox)
        return medium.run(start_timeout_s)
