"""Robot programs: pure state machines stepped once per tick, identical in every runtime.

``program.step(inbox) -> (reply, fix_or_None)``. The batch simulator calls it in a loop; the
robot process calls it on each Inbox that arrives over Zenoh. Nothing here reads a clock, a
global or a socket, and every random choice comes from a counter-based stream whose counter words are the
robot and the tick, so the same inboxes give the same replies and fixes anywhere.

Agent protocol (the paper's): stand still; for each beacon A, B, C in turn tune the radio to its
channel and average ``K`` packets per receiver; compute a fix; move; repeat ``fixes`` times.

Beacon failover: when an inbox says a beacon left the swarm, every agent runs the same election
on the same roster at the same tick: the live agent with the smallest id that holds no beacon role
yet takes the lost role (with none left, every agent says so: ``failover-failed``).
With the ``surveyed`` localizer it stops, takes the lost beacon's channel and announces its own
last fix as its global coordinates, so every other agent goes on localizing in the original
frame. The robot-only (``paper``) setting cannot keep its frame: a new beacon elsewhere would
define another one, so its agents stop giving fixes and say why (``frame-lost``).

- :mod:`~swarm.core.programs.beacon`: :class:`BeaconProgram`;
- :mod:`~swarm.core.programs.agent`: :class:`AgentProgram`;
- :mod:`~swarm.core.programs.common`: what both share (:class:`Step`, reading runs, the packet
  schedule, running means);
- :mod:`~swarm.core.programs.spec`: :func:`robot_spec` and :func:`make_program`.
"""

from swarm.core.programs.agent import AgentProgram, AgentState
from swarm.core.programs.beacon import BeaconProgram
from swarm.core.programs.common import Accumulator, Step, packets_in_tick, runs_of
from swarm.core.programs.spec import make_program, robot_spec

__all__ = ["Accumulator", "AgentProgram", "AgentState", "BeaconProgram", "Step", "make_program", "packets_in_tick",
           "robot_spec", "runs_of"]
