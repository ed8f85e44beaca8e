"""Robot programs: pure state machines stepped once per tick, identical in every runtime.

``program.step(inbox) -> Action`` (:mod:`~swarm.core.programs.api`, the API users write their
programs on). A :class:`ProgramHost` steps a robot's program and checks its actions; the batch
simulator drives hosts in a loop, the robot process on each Inbox that arrives over Zenoh.
Nothing here reads a clock, a global or a socket, and every random choice comes from a
counter-based stream whose counter words are the robot and the tick, so the same inboxes give
the same actions and fixes anywhere. The built-in programs below use nothing users cannot.

Agent protocol (the paper's): stand still; for each beacon A, B, C in turn tune the radio to its
channel and average ``K`` packets per receiver; compute a fix; move; repeat ``fixes`` times.

Beacon failover: when an inbox says a beacon left the swarm, every agent runs the same election
on the same roster at the same tick: the live agent with the smallest id that holds no beacon role
yet takes the lost role (with none left, every agent says so: ``failover-failed``).
With the ``surveyed`` localizer it stops, takes the lost beacon's channel and announces its own
last fix as its global coordinates, so every other agent goes on localizing in the original
frame. The robot-only (``paper``) setting cannot keep its frame: a new beacon elsewhere would
define another one, so its agents stop giving fixes and say why (``frame-lost``).

- :mod:`~swarm.core.programs.api`: :class:`Program` and :class:`Action`, the users' API;
- :mod:`~swarm.core.programs.listening`: :class:`BeaconFix`, the stop-and-listen fix as a part;
- :mod:`~swarm.core.programs.host`: :class:`ProgramHost` and :class:`Step`, the runtime's side;
- :mod:`~swarm.core.programs.beacon`: :class:`BeaconProgram`;
- :mod:`~swarm.core.programs.agent`: :class:`AgentProgram`;
- :mod:`~swarm.core.programs.common`: what both share (the packet schedule, running means);
- :mod:`~swarm.core.programs.spec`: :func:`robot_spec`.
"""

from swarm.core.programs.agent import AgentProgram, AgentState
from swarm.core.programs.api import Action, Program
from swarm.core.programs.beacon import BeaconProgram
from swarm.core.programs.common import Accumulator, packets_in_tick
from swarm.core.programs.listening import BeaconFix
from swarm.core.programs.host import REFUSALS, ProgramHost, Step, program_reference
from swarm.core.programs.spec import robot_spec

__all__ = ["REFUSALS", "Accumulator", "Action", "AgentProgram", "AgentState", "BeaconFix", "BeaconProgram", "Program", "ProgramHost",
           "Step", "packets_in_tick", "program_reference", "robot_spec"]
