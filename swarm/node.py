"""The robot process: a thin shell that moves messages between Zenoh and a robot program.

It asks the medium for its :class:`RobotSpec`, then for every Inbox on its rx key steps the
program and publishes the tick's bursts (``tx/<channel>/<id>``), any fix (``pose/<id>``) and
its report (``report/<id>``). It subscribes to nothing else but the run's control key and the
medium's liveliness: ground truth never reaches it, by wiring.
"""

from __future__ import annotations

import time

from . import codec
from .bus import Bus, BusConfig, BusError
from .keys import Keys
from .process import Mailbox, Rejections, setup_logging, stop_on_signals
from .protocol import make_program

EXIT_OK, EXIT_NO_SPEC, EXIT_MEDIUM_LOST, EXIT_BUS = 0, 4, 5, 6


def fetch_spec(bus: Bus, keys: Keys, robot_id: str, timeout_s: float):
    """Ask the medium for this robot's spec until it answers or ``timeout_s`` passes."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for _key, payload in bus.query(keys.spec(robot_id), timeout_s=1.0):
            return codec.decode_spec(payload)
        time.sleep(0.05)  # retry pacing while the medium starts; not a readiness wait
    return None


def run_robot(run: str, robot_id: str, bus_config: BusConfig, spec_timeout_s: float = 30.0) -> int:
    """Run robot ``robot_id`` of run ``run`` until shutdown; returns the exit code."""
    log = setup_logging(f"robot {robot_id}")
    keys = Keys(run)
    mailbox = Mailbox()
    stop_on_signals(mailbox)
    rejections = Rejections(log)
    try:
        bus = Bus(bus_config)
    except BusError as exc:
        log.error("%s", exc)
        return EXIT_BUS
    with bus:
        try:
            spec = fetch_spec(bus, keys, robot_id, spec_timeout_s)
        except codec.CodecError as exc:
            log.error("the medium's spec is unreadable: %s", exc)
            return EXIT_NO_SPEC
        if spec is None:
            log.error("no spec from the medium within %.0f s", spec_timeout_s)
            return EXIT_NO_SPEC
        program = make_program(spec)
        bus.subscribe(keys.rx(robot_id), lambda _k, p: mailbox.post("rx", p))
        bus.subscribe(keys.control, lambda _k, p: mailbox.post("control", p))
        bus.watch_liveliness(keys.alive("service", "medium"), lambda _k, alive: mailbox.post("medium", alive))
        bus.serve(keys.introspect(robot_id), lambda _k: codec.encode_names("introspect", bus.subscriptions))
        bus.declare_token(keys.alive("robot", robot_id))
        log.info("ready as %s", spec.role)
        expected_tick = 0
        while True:
            item = mailbox.take(timeout_s=1.0)
            if item is None:
                continue
            kind = item[0]
            if kind == "signal":
                return EXIT_OK
            if kind == "medium" and not item[1]:
                log.error("the medium is gone; stopping")
                return EXIT_MEDIUM_LOST
            if kind == "control":
                try:
                    if codec.decode_control(item[1]) == "shutdown":
                        return EXIT_OK
                except codec.CodecError as exc:
                    rejections.reject(exc.reason, str(exc))
                continue
            if kind != "rx":
                continue
            try:
                inbox = codec.decode_inbox(item[1])
            except codec.CodecError as exc:
                rejections.reject(exc.reason, str(exc))
                continue
            if inbox.tick < expected_tick:
                rejections.reject("stale-tick", f"inbox of tick {inbox.tick} after {expected_tick - 1}")
                continue
            expected_tick = inbox.tick + 1
            step = program.step(inbox)
            for seq, burst in enumerate(step.report.bursts):
                bus.put(keys.tx(burst.channel, robot_id), codec.encode_burst(robot_id, inbox.tick, seq, burst))
            if step.pose is not None:
                bus.put(keys.pose(robot_id), codec.encode_pose(step.pose))
            bus.put(keys.report(robot_id), codec.encode_report(step.report))
