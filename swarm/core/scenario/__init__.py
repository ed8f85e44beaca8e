"""Scenario files: TOML loaded into frozen dataclasses and validated.

Every problem names the file and the key path (``demo.toml: radio.sigma: must be >= 0, got
-0.1``) and raises :class:`ScenarioError`. A scenario holds:

``seed``, ``dt_s`` (tick length), ``max_ticks``, ``channels`` (the radio channels in use);
``[radio]`` the signal model and its noise knobs, documented on :class:`RadioConfig`;
``[beacons]`` the beacon packet rate; ``[agent]`` the agents' program (by default the paper's
localization protocol), its ``[agent.motion]`` and the localizer; ``[chatter]`` the built-in
agents' cross-talk; ``[messages]`` the data messages' size and power; ``[layouts.NAME]`` custom receiver
layouts; ``[[robots]]`` each robot's id, role, initial pose, layout and (beacons) channel.

Overrides use dotted key paths, as on the command line (``--set radio.sigma=0.2``); a robot is
addressed by its id or its index: ``robots.r1.position=[1, 2, 0]``. Values are parsed as TOML,
falling back to a bare string.

- :mod:`~swarm.core.scenario.schema`: the dataclasses and reserved names;
- :mod:`~swarm.core.scenario.conversion`: plain data into the dataclasses (:func:`convert`);
- :mod:`~swarm.core.scenario.validation`: the checks, one validator per section;
- :mod:`~swarm.core.scenario.loading`: files, shipped scenarios and overrides;
- :mod:`~swarm.core.scenario.signals`: the radio model and channel rules of ``[radio]``.
"""

from swarm.core.scenario.conversion import convert
from swarm.core.scenario.loading import apply_overrides, load_scenario, parse_scenario, parse_value, scenario_text
from swarm.core.scenario.schema import (
    BEACON_ROLE_NAMES,
    BUILTIN_LAYOUTS,
    BUILTIN_PROGRAMS,
    DEFAULT_SCENARIO,
    RESERVED_NAMES,
    RESERVED_PREFIXES,
    ROBOT_ID,
    SERVICE_NAMES,
    AgentConfig,
    BeaconsConfig,
    ChatterConfig,
    FaultConfig,
    LayoutConfig,
    MessagesConfig,
    MotionConfig,
    RadioConfig,
    RobotConfig,
    Scenario,
    ScenarioError,
    SecurityConfig,
    reserved_name,
)
from swarm.core.scenario.signals import channel_rules, signal_model

__all__ = [
    "BEACON_ROLE_NAMES", "BUILTIN_LAYOUTS", "BUILTIN_PROGRAMS", "DEFAULT_SCENARIO", "RESERVED_NAMES", "RESERVED_PREFIXES", "ROBOT_ID",
    "SERVICE_NAMES", "AgentConfig", "BeaconsConfig", "ChatterConfig", "FaultConfig", "LayoutConfig", "MessagesConfig", "MotionConfig",
    "RadioConfig", "RobotConfig", "Scenario", "ScenarioError", "SecurityConfig", "apply_overrides", "channel_rules",
    "convert", "load_scenario", "parse_scenario", "parse_value", "reserved_name", "scenario_text", "signal_model",
]
