"""What a robot is told about its scenario."""

from __future__ import annotations

from swarm.core.messages import RobotSpec
from swarm.core.scenario import BEACON_ROLE_NAMES, Scenario


def robot_spec(scenario: Scenario, robot_id: str) -> RobotSpec:
    """What robot ``robot_id`` is told about ``scenario`` (no positions of anyone)."""
    robot = scenario.robot(robot_id)
    layout = scenario.layout_of(robot)
    program, params = scenario.program_of(robot)
    return RobotSpec(
        id=robot.id,
        role=robot.role,
        receiver_names=layout.names,
        receiver_positions=tuple(tuple(float(v) for v in p) for p in layout.positions),
        seed=scenario.seed,
        dt_s=scenario.dt_s,
        slots_per_tick=scenario.slots_per_tick,
        channels=scenario.channels,
        beacon_channels=scenario.beacon_channels,
        beacon_ids={r.role[-1]: r.id for r in scenario.robots if r.role in BEACON_ROLE_NAMES},
        agents=tuple(r.id for r in scenario.robots if r.role == "agent"),
        radio=scenario.radio,
        beacons=scenario.beacons,
        agent=scenario.agent,
        chatter=scenario.chatter,
        messages=scenario.messages,
        channel=robot.channel,
        program=program,
        params=params,
        step_timeout_s=scenario.step_timeout_ms / 1000.0,
    )

