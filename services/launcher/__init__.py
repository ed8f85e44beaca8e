"""``swarm launch``: start router, recorder, medium and one process per robot; supervise; stop.

The launcher is split by what each part is responsible for; read them in this order:

- :mod:`~services.launcher.plan`: the launch plan, pure: which processes a run starts, in which
  order, on which host, with which command line (and which robots a spawner forks).
- :mod:`~services.launcher.run`: :class:`Launcher`, one run: make its security files, start
  what the plan says, follow the run on the bus, stop everyone in order.
- :mod:`~services.launcher.supervision`: starting processes, waiting for a router to listen,
  noticing crashes, stopping groups with grace periods.
- :mod:`~services.launcher.spawner_client`: the launcher's end of a spawner, which forks robots.
- :mod:`~services.launcher.faults`: the scenario's ``[[faults]]``, played at their ticks.
- :mod:`~services.launcher.summary`: the run's progress, its scored fixes, the summary JSON and
  the exit code.
- :mod:`~services.launcher.command`: the ``swarm launch`` command (progress line, table, Ctrl-C).
- :mod:`~services.launcher.hosts`: the hosts file of a multi-host run.
"""

from services.launcher.command import launch, spawn_viewer
from services.launcher.run import Launcher
from services.launcher.supervision import free_port

__all__ = ["Launcher", "free_port", "launch", "spawn_viewer"]
