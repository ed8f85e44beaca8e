"""The world: ground truth, motion and radio delivery; the core of the medium service.

One :meth:`World.step` per tick: given every live robot's :class:`~swarm.core.messages.Reply`
for tick ``k`` it computes what each robot's radio receives during tick ``k`` (poses at tick
``k``), integrates the motion commands to tick ``k + 1``, and returns each robot's
:class:`~swarm.core.messages.Inbox` for tick ``k + 1``. The batch simulator and the medium
process both drive exactly this class.

- :mod:`~swarm.core.world.world`: :class:`World`, the robots' poses and the tick;
- :mod:`~swarm.core.world.motion`: the unicycle, the motors' limits and odometry;
- :mod:`~swarm.core.world.air`: what the replies put on air, as values;
- :mod:`~swarm.core.world.delivery`: the tick's deliveries, stage by stage;
- :mod:`~swarm.core.world.cache`: what is kept from tick to tick, and the one rule that drops it;
- :mod:`~swarm.core.world.inboxes`: each robot's inbox laid out from the deliveries.
"""

from swarm.core.world.delivery import NOISE_BLOCK_DRAWS, NOISE_TICKS_AHEAD
from swarm.core.world.world import World

__all__ = ["NOISE_BLOCK_DRAWS", "NOISE_TICKS_AHEAD", "World"]
