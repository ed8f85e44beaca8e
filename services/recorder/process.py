"""The recorder process: subscribe to the run, log every message, finish the file.

:func:`run_recorder` opens the file (and live viewers), subscribes (:meth:`Inputs.subscribe`),
takes messages until the run is over (:meth:`Inputs.take_until_done`, then the robots' last
words), logs the rejections, and finalizes the file (:func:`finish_file`). Every message goes
through :meth:`Inputs.record`, where the key and sender checks are.

The fixes come scored, once, from the medium (``fix/<robot>``). The end of the run is a
handshake (:mod:`swarm.wire.protocol`): the recorder answers every final status with the scored
fixes it has logged (``ack/recorder``); the medium sends again what a short answer lacks, and
leaves once the answer is complete. Told to stop, the recorder goes on taking messages until it
has acknowledged every fix or the medium is gone (then nothing more will come): no timer decides
what is recorded.
"""

from __future__ import annotations

import threading
import time

from services.recorder.finalize import FINALIZE_TIMEOUT_S, finalize_recording
from services.recorder.rrd import Recorder, Streams, open_recording, open_viewer_stream
from swarm.runtime.exits import ExitCode
from swarm.runtime.process import STOP_GRACE_S, Mailbox, Rejections, arm_watchdog, setup_logging, stop_on_signals
from swarm.wire import codec
from swarm.wire.bus import BusConfig, open_bus
from swarm.wire.keys import KeyExprError, Keys

#: After the file is final, a recorder streaming to a viewer waits at most this long to exit.
VIEWER_GRACE_S = 1.0
#: Stopped by a signal, the recorder finalizes within what its watchdog leaves (STOP_GRACE_S from
#: the signal) less this margin.
WATCHDOG_MARGIN_S = 1.0
#: After the robots have left, messages are still taken for this long, seconds (see take_last_words).
LAST_WORDS_S = 0.25
#: The radio model's reading unit -> how the RSSI plot shows it (see Recorder.rssi_unit).
RSSI_UNITS = {"webots": "dB", "log-distance": "dBm"}


class Inputs:
    """The run's messages, from the bus to the :class:`Recorder`."""

    def __init__(self, keys: Keys, bus, mailbox: Mailbox, recorder: Recorder, rejections: Rejections) -> None:
        self.keys = keys
        self.bus = bus
        self.mailbox = mailbox
        self.recorder = recorder
        self.rejections = rejections
        self.listening_to_rx: str | None = None
        self.robots_alive: set[str] = set()
        self.medium_alive = False
        self.acknowledged = False
        #: When a signal came (it arms the watchdog: the finalize must end before it fires).
        self.signalled_at: float | None = None

    def subscribe(self, rssi_robot: str | None) -> None:
        keys, bus, post = self.keys, self.bus, self.mailbox.post
        bus.subscribe(keys.truth, lambda k, p: post("truth", p, k))
        bus.subscribe(keys.fix("*"), lambda k, p: post("fix", p, k))
        bus.subscribe(keys.event("*"), lambda k, p: post("event", p, k))
        bus.subscribe(keys.status, lambda k, p: post("status", p, k))
        bus.subscribe(keys.control, lambda _k, p: post("control", p))
        if rssi_robot:  # before its token, which the medium waits for: no inbox is missed
            self.listen_to_rx(rssi_robot)
        bus.serve(keys.introspect("recorder"), lambda _k: codec.encode_names("introspect", bus.subscriptions))
        bus.declare_token(keys.alive("service", "recorder"))
        bus.watch_liveliness(keys.alive("robot", "*"), lambda k, up: post("alive", up, k))
        bus.watch_liveliness(keys.alive("service", "medium"), lambda k, up: post("medium-alive", up, k))

    def listen_to_rx(self, robot: str) -> None:
        """Subscribe to ``robot``'s inbox (only the RSSI robot's is ever decoded)."""
        self.listening_to_rx = self.keys.rx(robot)
        self.bus.subscribe(self.listening_to_rx, lambda k, p: self.mailbox.post("rx", p, k))

    def record(self, item: tuple) -> None:
        """Log one message ``(kind, payload, key)`` of the run (a truth, pose, event, status or
        inbox). Bad input is counted, never raised: the session must go on."""
        keys, recorder, rejections = self.keys, self.recorder, self.rejections
        kind, payload, key = item
        try:
            if kind == "truth":
                recorder.truth(*codec.decode_truth(payload))
                if recorder.rssi_robot and not self.listening_to_rx:
                    self.listen_to_rx(recorder.rssi_robot)  # chosen with the first truth
            elif kind == "fix":
                record = codec.decode_fix_record(payload)
                keys.sender(key, record.robot)  # the record of robot r travels on fix/r
                recorder.scored_fix(record)
            elif kind == "event":
                event = codec.decode_event(payload)
                source = keys.parse(key)[1]
                if source != "medium" and event["robot"] != source:  # the medium reports on robots
                    rejections.reject("mismatch", f"event on {key} claims to be from {event['robot']!r}")
                    return
                recorder.event(event)
            elif kind == "status":
                recorder.status(codec.decode_status(payload))
            elif kind == "rx":
                for inbox in codec.decode_inboxes(payload)[0]:  # a batch when it had committed
                    recorder.rx(keys.parse(key)[1], inbox)
        except codec.CodecError as exc:
            rejections.reject(exc.reason, f"{kind} on {key}: {exc}")
        except KeyExprError as exc:
            rejections.reject(exc.reason, str(exc))
        except Exception as exc:  # well formed yet impossible to log
            rejections.reject("field", f"{kind} on {key}: {type(exc).__name__}: {exc}")

    def take_until_done(self) -> None:
        """Take and log messages until told to stop (the launcher's shutdown, or a signal) and
        then until nothing more is to come: the end acknowledged, or the medium gone; and the
        robots gone, whose last words (rejection counts) come just before their tokens go."""
        stopping = False
        while not (stopping and self._nothing_more_to_come()):
            item = self.mailbox.take(0.2)
            if item is None:
                continue
            if item[0] == "alive":
                (self.robots_alive.add if item[1] else self.robots_alive.discard)(item[2])
            elif item[0] == "medium-alive":
                self.medium_alive = item[1]
            elif item[0] == "signal":
                self.signalled_at = self.signalled_at or time.monotonic()
                stopping = True
            elif item[0] == "control":
                stopping = True
            else:
                self.record(item)
                self._acknowledge(final_status=item[0] == "status" and self.recorder.finished)

    def _nothing_more_to_come(self) -> bool:
        if self.signalled_at is not None and not self.recorder.finished:
            return True  # a signal before the run ended: the watchdog is armed, stop now
        return (self.acknowledged or not self.medium_alive) and not self.robots_alive

    def _acknowledge(self, final_status: bool) -> None:
        """Answer every final status with the scored fixes logged, short or not (the medium sends
        again what a short one lacks), and say it once more when they are complete."""
        complete = self.recorder.complete()
        if final_status or (complete and not self.acknowledged):
            self.acknowledged = self.acknowledged or complete
            self.bus.put(self.keys.ack("recorder"), codec.encode_ack("recorder", dict(self.recorder.scored.counts)))

    def take_last_words(self) -> None:
        """A token's end is a declaration, which Zenoh sends ahead of data: a robot's last words
        can arrive just after it is seen gone. Take what comes in a short while."""
        settle_until = time.monotonic() + LAST_WORDS_S
        while (left := settle_until - time.monotonic()) > 0 and (item := self.mailbox.take(left)) is not None:
            if item[0] not in ("alive", "signal", "control"):
                self.record(item)

    def report_rejections(self) -> None:
        """Never silent: the rejected inputs into the session, and to the launcher."""
        if not self.rejections.counts:
            return
        recorder = self.recorder
        counts = dict(self.rejections.counts)
        text = f"{sum(counts.values())} inputs rejected"
        recorder.event({"tick": recorder.last_tick, "kind": "rejections", "robot": "recorder", "text": text,
                        "rejections": counts})
        self.bus.put(self.keys.event("recorder"),
                     codec.encode_event(recorder.last_tick, "rejections", "recorder", text, rejections=counts))


def open_streams(run: str, output: str, viewer_urls) -> tuple:
    """The file's stream, and the one every log call goes to (the file and, once connected,
    each viewer)."""
    rec = open_recording(run, output)
    if not viewer_urls:
        return rec, rec
    streams = Streams([rec])
    for url in viewer_urls:
        # Connecting blocks (5 s for a viewer that is not there): never on the recording's path.
        threading.Thread(target=lambda u=url: streams.streams.append(open_viewer_stream(run, u)), daemon=True).start()
    return rec, streams


def finish_file(recorder: Recorder, rec, target, output: str, signalled_at: float | None, log) -> None:
    """Flush everything, close the file's stream, and finalize it within what is left."""
    recorder.send_blueprint()  # a run that never ticked still opens laid out
    recorder.flush_truth()
    rec.flush()
    rec.disconnect()
    for viewer in target.streams[1:] if isinstance(target, Streams) else []:
        viewer.flush(timeout_sec=0.0)  # start sending what is left; never wait on a viewer
    budget = FINALIZE_TIMEOUT_S
    if signalled_at is not None:
        budget = signalled_at + STOP_GRACE_S - WATCHDOG_MARGIN_S - time.monotonic()
    if budget > 0:
        finalize_recording(output, log, budget)
    else:
        log.warning("stopped by a signal: %s left without its footer; `rerun rrd optimize` adds it", output)


def run_recorder(run: str, bus_config: BusConfig, output: str, dt_s: float, viewer_urls: list[str] = (),
                 rssi_robot: str | None = None, radio_model: str = "webots") -> int:
    """Record run ``run`` into ``output`` (and stream to the Rerun viewers at ``viewer_urls``),
    with ``rssi_robot``'s inboxes as RSSI (named up front, it is listened to before the run
    starts; otherwise the first agent of the first truth, from then on), plotted in the unit of
    ``radio_model``'s readings (:data:`RSSI_UNITS`)."""
    log = setup_logging("recorder")
    mailbox = Mailbox()
    stop_on_signals(mailbox)
    rec, target = open_streams(run, output, viewer_urls)
    recorder = Recorder(target, dt_s, rssi_robot, RSSI_UNITS.get(radio_model, "dB"))
    bus = open_bus(bus_config, log)
    if bus is None:
        return ExitCode.BUS
    inputs = Inputs(Keys(run), bus, mailbox, recorder, Rejections(log))
    try:
        with bus:
            inputs.subscribe(rssi_robot)
            log.info("recording to %s", output)
            inputs.take_until_done()
            inputs.take_last_words()
            inputs.report_rejections()
    finally:
        finish_file(recorder, rec, target, output, inputs.signalled_at, log)
    log.info("wrote %s (%d fixes)", output, sum(recorder.scored.counts.values()))
    if viewer_urls:
        arm_watchdog(VIEWER_GRACE_S, code=ExitCode.OK)  # the file is final: leave even if a viewer lingers
    return ExitCode.OK
