"""The recorder: the only process that imports rerun. Writes a run to one ``.rrd`` file.

It subscribes to truth, poses, events, status and the robots' inboxes (``rx/*``, read only: the
wire is the medium's, unchanged; only the RSSI robot's are decoded) and logs them on two
timelines, ``sim_time`` (seconds of simulated time) and ``tick``. Entity paths:

==========================================  ==================================================
``/world/beacons/<id>``                     Points3D, a beacon's true position, labelled; with
                                            AnyValues ``position`` (float64 x, y, z), ``role``
``/world/robots/<id>/truth``                Points3D, true position (every 10 ticks and each fix)
``/world/robots/<id>/truth/heading``        Arrows3D, true heading (same ticks)
``/world/robots/<id>/trail``                LineStrips3D, the path so far, at each fix
``/world/robots/<id>/estimate``             Points3D, each fix's estimated position
``/world/robots/<id>/estimate/heading``     Arrows3D, each fix's estimated heading
``/world/robots/<id>/error``                LineStrips3D, truth to estimate, at each fix
``/world/robots/<id>/uncertainty``          Ellipsoids3D, 2-sigma ellipse (fixes with covariance)
``/fixes/<id>``                             AnyValues, every fix (failed ones too) as float64,
                                            the fields of :class:`~swarm.core.evaluate.FixRecord`
                                            (see :data:`FIX_FIELDS`); the row's ``tick`` is
                                            the fix's tick. ``swarm report`` rebuilds from it
``/metrics/error/<id>``                     Scalars, position error of each fix, metres
``/metrics/rssi/<id>/ch<channel>``          Scalars, mean RSSI over every packet and receiver
                                            the RSSI robot (the first agent, or
                                            ``Recorder(rssi_robot=...)``) heard on ``channel``
                                            during a tick (in the radio model's unit), logged
                                            at that tick
``/metrics/rejections/<source>/<kind>``     Scalars, input the medium or a robot rejected, at the end
``/events``                                 TextLog: start, robots lost, finish, rejections
==========================================  ==================================================

The recording also holds a blueprint (:func:`blueprint`), sent once the first truth names the
robots: the arena in 3D on the left; on the right, the error of every robot over sim time, the
RSSI per channel of the first agent, and tabs with the event log and the table of fixes.

All positions are in the beacons' global frame (A at the origin, B on +x).
"""

from __future__ import annotations

import functools
import importlib.util
import os
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from swarm.runtime.exits import ExitCode
from swarm.wire import codec
from swarm.wire.bus import BusConfig, open_bus
from swarm.core.evaluate import FixRecord, FixScorer
from swarm.wire.keys import KeyExprError, Keys
from swarm.core.messages import END_STATES, RADIO_OFF, Inbox
from swarm.runtime.process import (
    STOP_GRACE_S,
    Mailbox,
    Rejections,
    arm_watchdog,
    die_with_parent,
    setup_logging,
    stop_on_signals,
)

APP_ID = "rssi-swarm"
#: After the file is final, a recorder streaming to a viewer waits at most this long to exit.
VIEWER_GRACE_S = 1.0
ARROW_M = 0.3
#: Keep every this many ticks of a robot's path in its trail, and that many points at most.
TRAIL_EVERY = 5
TRAIL_POINTS = 400
#: Rows are gathered into chunks over this many wall seconds: true poses by the recorder (sent
#: as columns), every other log call by the file stream's batcher (rerun's default is 200 ms).
#: Fewer, larger chunks make a smaller file and a cheaper finalize; a live viewer sees the truth
#: at most this late.
CHUNK_S = 1.0
#: The file is written without rerun's footer (a manifest of every chunk, which rerun-sdk keeps in
#: memory until the file closes: the recorder grew ~0.35 MiB/s at 16 robots) and finalized at the
#: end: ``rerun rrd optimize`` compacts the chunks and writes the footer, within this many seconds.
#: Stopped by a signal, the recorder finalizes within what its watchdog leaves (STOP_GRACE_S from
#: the signal) less ``WATCHDOG_MARGIN_S``. A session it cannot finalize in time stays a valid,
#: footer-less .rrd.
FINALIZE_TIMEOUT_S = 60.0
WATCHDOG_MARGIN_S = 1.0
#: After the robots have left, messages are still taken for this long, seconds (see run_recorder).
LAST_WORDS_S = 0.25
#: On shutdown, wait at most this long for fixes the medium counted but that have not arrived
#: (the launcher's grace for the recorder is longer).
DRAIN_TIMEOUT_S = 2.0
#: The AnyValues fields logged on ``/fixes/<id>`` per fix, as ``FixRecord`` attributes. Floats are
#: float64 (exact); ``truth``/``estimate`` hold 3 values, ``covariance`` the n x n matrix row by
#: row. A field that is None (a failed fix has no estimate) has no value in its row (it is
#: dropped while the field is untyped, else logged empty); the reader maps both back to None.
FIX_FIELDS = (
    "index", "sim_time_s", "method", "truth", "truth_heading_rad", "estimate", "heading_rad",
    "error_m", "heading_error_rad", "reason", "covariance",
)
#: Timelines of the recording (never component names).
TIMELINES = ("tick", "sim_time", "log_time")


def heading_vector(heading: float) -> list[float]:
    return [ARROW_M * float(np.cos(heading)), ARROW_M * float(np.sin(heading)), 0.0]


def covariance_ellipse(covariance: np.ndarray) -> tuple[list[float], list[float]]:
    """2-sigma half sizes and the rotation (xyzw quaternion about z) of the xy covariance."""
    values, vectors = np.linalg.eigh(np.asarray(covariance)[:2, :2])
    half = 2.0 * np.sqrt(np.maximum(values, 0.0))
    angle = float(np.arctan2(vectors[1, 1], vectors[0, 1]))  # the major axis (largest value)
    return [float(half[1]), float(half[0]), 0.01], [0.0, 0.0, float(np.sin(angle / 2)), float(np.cos(angle / 2))]


def blueprint(rssi_robot: str | None = None) -> rrb.Blueprint:
    """The layout a session opens with.

    Left (3/5 of the width): ``/world`` in 3D (beacons labelled, true and estimated poses with
    heading arrows, error lines, uncertainty ellipses, trails). Right, top to bottom: every
    robot's error over sim time (``/metrics/error``), the RSSI per channel of ``rssi_robot``
    (``/metrics/rssi/<rssi_robot>``; every robot's when None), and tabs with the event log
    (``/events``) and the table of fixes (``/fixes``). The time panel shows ``sim_time``.
    """
    rssi = "/metrics/rssi" if rssi_robot is None else f"/metrics/rssi/{rssi_robot}"
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="Arena"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/metrics/error", name="Position error (m)"),
                rrb.TimeSeriesView(origin=rssi, name=f"RSSI per channel: {rssi_robot or 'all robots'}"),
                rrb.Tabs(
                    rrb.TextLogView(origin="/events", name="Events"),
                    rrb.DataframeView(origin="/fixes", name="Fixes"),
                ),
                row_shares=[1, 1, 1],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="sim_time"),
    )


def fix_values(record: FixRecord) -> dict:
    """The AnyValues of ``record`` on ``/fixes/<id>`` (:data:`FIX_FIELDS`, float64)."""
    values = {}
    for name in FIX_FIELDS:
        value = getattr(record, name)
        if value is None:
            pass  # dropped while untyped, else an empty value: the row has none
        elif name == "covariance":
            value = np.asarray(value, dtype=np.float64).ravel()
        elif name in ("truth", "estimate"):
            value = np.asarray(value, dtype=np.float64)
        elif isinstance(value, float):
            value = np.float64(value)
        values[name] = value
    return values


class Recorder:
    """Turns the run's messages into Rerun log calls."""

    def __init__(self, rec: rr.RecordingStream, dt_s: float, rssi_robot: str | None = None) -> None:
        self.rec = rec
        #: Whose RSSI is logged: this robot, or (None) the first agent the first truth names.
        self.rssi_robot = rssi_robot
        self.dt_s = dt_s
        self.scorer = FixScorer(dt_s, keep_records=False)  # each fix is logged once, then counted
        self.trails: dict[str, list[list[float]]] = {}
        self.beacons: dict[str, np.ndarray] = {}
        self.expected: dict[str, int] = {}
        self.finished = False
        self.blueprint_sent = False
        self._series: set[str] = set()
        self._truth_ticks: dict[str, list[int]] = {}
        self._truth_poses: dict[str, list[np.ndarray]] = {}
        self._truth_sent_at = time.monotonic()
        self._last_truth = -1

    @property
    def last_tick(self) -> int:
        """The last tick whose truth was logged (0 before any)."""
        return max(self._last_truth, 0)

    def at(self, tick: int) -> None:
        self.rec.set_time("tick", sequence=tick)
        self.rec.set_time("sim_time", duration=tick * self.dt_s)

    def send_blueprint(self, rssi_robot: str | None) -> None:
        """Send :func:`blueprint` (once) as the active and default layout."""
        if not self.blueprint_sent:
            self.blueprint_sent = True
            self.rec.send_blueprint(blueprint(rssi_robot), make_active=True, make_default=True)

    def truth(self, tick: int, ids, roles, poses: np.ndarray) -> None:
        if tick <= self._last_truth:  # sent again after a reconnection: only the scorer needs it
            for record in self.scorer.add_truth(tick, ids, poses):
                self.fix(record)
            return
        self._last_truth = tick
        if self.rssi_robot is None:
            agents = [rid for rid, role in zip(ids, roles) if role == "agent"]
            self.rssi_robot = agents[0] if agents else (ids[0] if ids else None)
        self.send_blueprint(self.rssi_robot)
        self.at(tick)
        for rid, role, pose in zip(ids, roles, poses):
            if role.startswith("beacon"):
                if rid not in self.beacons or not np.array_equal(self.beacons[rid], pose):
                    self.beacons[rid] = pose
                    label = f"{rid} ({role})"
                    self.rec.log(
                        f"/world/beacons/{rid}",
                        rr.Points3D([pose[:3]], labels=[label], radii=[0.2], show_labels=True),
                        rr.AnyValues(position=np.asarray(pose[:3], dtype=np.float64), role=role),
                    )
                continue
            self._truth_ticks.setdefault(rid, []).append(tick)
            self._truth_poses.setdefault(rid, []).append(pose)
            if tick % TRAIL_EVERY == 0:
                trail = self.trails.setdefault(rid, [])
                trail.append([float(v) for v in pose[:3]])
                del trail[:-TRAIL_POINTS]
        if time.monotonic() - self._truth_sent_at >= CHUNK_S:
            self.flush_truth()
        for record in self.scorer.add_truth(tick, ids, poses):
            self.fix(record)

    def flush_truth(self) -> None:
        """Send the buffered true poses as columns: one call per robot per batch of ticks, not
        two log calls per robot per tick (which is what limits the recorder at 64 robots)."""
        self._truth_sent_at = time.monotonic()
        for rid, ticks in self._truth_ticks.items():
            if not ticks:
                continue
            poses = np.array(self._truth_poses[rid], dtype=float)
            indexes = [rr.TimeColumn("tick", sequence=ticks),
                       rr.TimeColumn("sim_time", duration=np.asarray(ticks, dtype=float) * self.dt_s)]
            base = f"/world/robots/{rid}"
            self.rec.send_columns(f"{base}/truth", indexes=indexes,
                                  columns=rr.Points3D.columns(positions=poses[:, :3], radii=[0.1] * len(ticks)))
            vectors = ARROW_M * np.stack([np.cos(poses[:, 3]), np.sin(poses[:, 3]), np.zeros(len(ticks))], axis=1)
            self.rec.send_columns(f"{base}/truth/heading", indexes=indexes,
                                  columns=rr.Arrows3D.columns(origins=poses[:, :3], vectors=vectors))
            ticks.clear()
            self._truth_poses[rid].clear()

    def pose(self, report) -> None:
        for record in self.scorer.add_pose(report):
            self.fix(record)

    def _series_style(self, path: str, style) -> None:
        if path not in self._series:
            self._series.add(path)
            self.rec.log(path, style, static=True)

    def rx(self, robot: str, inbox: Inbox) -> None:
        """Log the mean RSSI the RSSI robot heard during the tick before ``inbox.tick``, on the
        channel it listened to; inboxes of other robots are ignored."""
        if robot != self.rssi_robot:
            return
        readings = np.asarray(inbox.readings, dtype=float)
        readings = readings[np.isfinite(readings)]
        if inbox.channel == RADIO_OFF or readings.size == 0 or inbox.tick < 1:
            return
        path = f"/metrics/rssi/{robot}/ch{inbox.channel}"
        self._series_style(path, rr.SeriesPoints(names=[f"ch {inbox.channel}"], marker_sizes=[2.0]))
        self.at(inbox.tick - 1)
        self.rec.log(path, rr.Scalars(float(readings.mean())))

    def fix(self, record: FixRecord) -> None:
        self.at(record.tick)
        base = f"/world/robots/{record.robot}"
        self.rec.log(f"/fixes/{record.robot}", rr.AnyValues(**fix_values(record)))
        if record.estimate is None:
            self.rec.log("/events", rr.TextLog(f"{record.robot}: fix {record.index} failed: {record.reason}", level="WARN"))
            return
        self.rec.log(f"{base}/estimate", rr.Points3D([record.estimate], radii=[0.08]))
        self.rec.log(f"{base}/estimate/heading", rr.Arrows3D(origins=[record.estimate], vectors=[heading_vector(record.heading_rad)]))
        self.rec.log(f"{base}/error", rr.LineStrips3D([[record.truth, record.estimate]]))
        self._series_style(f"/metrics/error/{record.robot}", rr.SeriesLines(names=[record.robot]))
        self.rec.log(f"/metrics/error/{record.robot}", rr.Scalars(record.error_m))
        if record.covariance is not None:
            half, quat = covariance_ellipse(np.array(record.covariance))
            self.rec.log(f"{base}/uncertainty", rr.Ellipsoids3D(centers=[record.estimate], half_sizes=[half], quaternions=[quat]))
        trail = self.trails.get(record.robot, [])[-TRAIL_POINTS:] + [list(record.truth)]
        self.rec.log(f"{base}/trail", rr.LineStrips3D([trail]))

    def event(self, event: dict) -> None:
        self.at(event["tick"])
        level = "WARN" if event["kind"] in ("robot-lost", "incomplete", "aborted") else "INFO"
        self.rec.log("/events", rr.TextLog(f"[{event['kind']}] {event['robot']}: {event['text']}", level=level))
        for kind, count in (event.get("rejections") or {}).items():
            self.rec.log(f"/metrics/rejections/{event['robot']}/{kind}", rr.Scalars(float(count)))

    def status(self, status: dict) -> None:
        if status["state"] in END_STATES:
            self.finished = True
            self.expected = status["fixes"]

    def complete(self) -> bool:
        """True when every fix the medium counted has been logged."""
        return self.finished and all(self.scorer.scored(r) >= n for r, n in self.expected.items())


class Streams:
    """The same log calls to several recording streams (the file, and live viewers)."""

    def __init__(self, streams: list[rr.RecordingStream]) -> None:
        self.streams = streams

    def __getattr__(self, name: str):
        def call(*args, **kwargs):
            for stream in self.streams:
                getattr(stream, name)(*args, **kwargs)

        return call


def open_recording(run: str, output: str) -> rr.RecordingStream:
    """The recording of run ``run``, streamed to ``output`` without a footer; ``flush()``,
    ``disconnect()`` and :func:`finalize_recording` finish the file."""
    rec = rr.RecordingStream(APP_ID, recording_id=run, batcher_config=rr.ChunkBatcherConfig(flush_tick=CHUNK_S))
    rec.set_sinks(rr.FileSink(output, write_footer=False))
    return rec


def rerun_executable() -> str:
    """The rerun command-line binary itself: the one rerun-sdk ships (``rerun_cli/rerun``), else
    ``rerun`` on the PATH (the ``rerun`` script is a Python wrapper that runs it as a child)."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        shipped = Path(spec.origin).with_name("rerun")
        if shipped.exists():
            return str(shipped)
    return "rerun"


def finalize_recording(output: str, log, timeout_s: float = FINALIZE_TIMEOUT_S) -> bool:
    """Compact ``output``'s chunks and give it its footer (``rerun rrd optimize``, written aside
    and moved over ``output`` only when complete); False, with a warning, if that failed."""
    path = Path(output)
    aside = path.with_name(f"{path.stem}.finalizing.rrd")
    command = [rerun_executable(), "rrd", "optimize", str(path), "-o", str(aside)]
    try:
        # Dies with the recorder; a timeout kills the optimizer itself (not a wrapper around it).
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s,
                              preexec_fn=functools.partial(die_with_parent, os.getpid()))
        if done.returncode == 0:
            os.replace(aside, path)
            log.info("finalized %s: chunks compacted, footer written", output)
            return True
        failure = (done.stderr.strip().splitlines() or [f"exit code {done.returncode}"])[-1]
    except (OSError, subprocess.TimeoutExpired) as exc:
        failure = str(exc)
    aside.unlink(missing_ok=True)
    log.warning("left %s without its footer (%s); `rerun rrd optimize` can add it", output, failure)
    return False


def open_viewer_stream(run: str, url: str) -> rr.RecordingStream:
    """The same recording streamed live to a viewer: a stream of its own, so that a viewer that
    is slow or gone can never hold up finalizing the file."""
    rec = rr.RecordingStream(APP_ID, recording_id=run)
    rec.set_sinks(rr.GrpcSink(url))
    return rec


def run_recorder(run: str, bus_config: BusConfig, output: str, dt_s: float, viewer_urls: list[str] = (),
                 rssi_robot: str | None = None) -> int:
    """Record run ``run`` into ``output`` (and stream to the Rerun viewers at ``viewer_urls``),
    with ``rssi_robot``'s inboxes as RSSI (named up front, it is listened to before the run
    starts; otherwise the first agent of the first truth, from then on)."""
    log = setup_logging("recorder")
    keys = Keys(run)
    mailbox = Mailbox()
    stop_on_signals(mailbox)
    rec = open_recording(run, output)
    streams = Streams([rec])
    for url in viewer_urls:
        # Connecting blocks (5 s for a viewer that is not there): never on the recording's path.
        threading.Thread(target=lambda u=url: streams.streams.append(open_viewer_stream(run, u)), daemon=True).start()
    recorder = Recorder(streams if viewer_urls else rec, dt_s, rssi_robot)
    bus = open_bus(bus_config, log)
    if bus is None:
        return ExitCode.BUS
    rejections = Rejections(log)
    signalled_at = None  # a signal arms the watchdog: the finalize must end before it fires
    try:
        with bus:
            post = mailbox.post
            bus.subscribe(keys.truth, lambda k, p: post("truth", p, k))
            bus.subscribe(keys.pose("*"), lambda k, p: post("pose", p, k))
            bus.subscribe(keys.event("*"), lambda k, p: post("event", p, k))
            bus.subscribe(keys.status, lambda k, p: post("status", p, k))
            bus.subscribe(keys.control, lambda _k, p: post("control", p))
            listening_to_rx = None
            if rssi_robot:  # before its token, which the medium waits for: no inbox is missed
                listening_to_rx = keys.rx(rssi_robot)
                bus.subscribe(listening_to_rx, lambda k, p: post("rx", p, k))
            bus.serve(keys.introspect("recorder"), lambda _k: codec.encode_names("introspect", bus.subscriptions))
            bus.declare_token(keys.alive("service", "recorder"))
            log.info("recording to %s", output)
            stop_at = None
            robots_alive: set[str] = set()
            bus.watch_liveliness(keys.alive("robot", "*"), lambda k, up: post("alive", up, k))
            def record(item: tuple) -> None:
                """Log one message ``(kind, payload, key)`` of the run (a truth, pose, event,
                status or inbox). Bad input is counted, never raised: the session must go on."""
                nonlocal listening_to_rx
                kind, payload, key = item
                try:
                    if kind == "truth":
                        recorder.truth(*codec.decode_truth(payload))
                        if recorder.rssi_robot and not listening_to_rx:
                            # Only the RSSI robot's inbox, chosen with the first truth.
                            listening_to_rx = keys.rx(recorder.rssi_robot)
                            bus.subscribe(listening_to_rx, lambda k, p: post("rx", p, k))
                    elif kind == "pose":
                        pose = codec.decode_pose(payload)
                        if keys.parse(key)[1] != pose.robot:  # a robot publishes only its own fixes
                            rejections.reject("mismatch", f"pose on {key} claims to be from {pose.robot!r}")
                            return
                        recorder.pose(pose)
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
                    rejections.reject("key", str(exc))
                except Exception as exc:  # well formed yet impossible to log
                    rejections.reject("field", f"{kind} on {key}: {type(exc).__name__}: {exc}")

            # On shutdown, wait (bounded) for the fixes in flight and for the robots to leave:
            # their last words (rejection counts) come just before they do.
            while stop_at is None or (time.monotonic() < stop_at and not (recorder.complete() and not robots_alive)):
                item = mailbox.take(0.2)
                if item is None:
                    continue
                if item[0] == "alive":
                    (robots_alive.add if item[1] else robots_alive.discard)(item[2])
                elif item[0] == "signal":
                    signalled_at = signalled_at or time.monotonic()
                    # After a finished run, wait briefly for fixes still in flight; else stop now.
                    stop_at = stop_at or time.monotonic() + (DRAIN_TIMEOUT_S if recorder.finished else 0.0)
                elif item[0] == "control":
                    # The launcher's shutdown and the medium's final status come from different
                    # sessions and may arrive in either order: wait (bounded) for both.
                    stop_at = stop_at or time.monotonic() + DRAIN_TIMEOUT_S
                else:
                    record(item)
            # A token's end is a declaration, which Zenoh sends ahead of data: a robot's last
            # words can arrive just after it is seen gone. Take what comes in a short while.
            settle_until = time.monotonic() + LAST_WORDS_S
            while (left := settle_until - time.monotonic()) > 0 and (item := mailbox.take(left)) is not None:
                if item[0] not in ("alive", "signal", "control"):
                    record(item)
            if rejections.counts:  # never silent: into the session, and to the launcher
                counts = dict(rejections.counts)
                text = f"{sum(counts.values())} inputs rejected"
                event = {"tick": recorder.last_tick, "kind": "rejections", "robot": "recorder", "text": text, "rejections": counts}
                recorder.event(event)
                bus.put(keys.event("recorder"), codec.encode_event(recorder.last_tick, "rejections", "recorder", text, rejections=counts))
    finally:
        recorder.send_blueprint(None)  # a run that never ticked still opens laid out
        recorder.flush_truth()
        rec.flush()
        rec.disconnect()
        for viewer in streams.streams[1:]:
            viewer.flush(timeout_sec=0.0)  # start sending what is left; never wait on a viewer
        budget = FINALIZE_TIMEOUT_S
        if signalled_at is not None:
            budget = signalled_at + STOP_GRACE_S - WATCHDOG_MARGIN_S - time.monotonic()
        if budget > 0:
            finalize_recording(output, log, budget)
        else:
            log.warning("stopped by a signal: %s left without its footer; `rerun rrd optimize` adds it", output)
    log.info("wrote %s (%d fixes)", output, sum(recorder.scorer.counts.values()))
    if viewer_urls:
        arm_watchdog(VIEWER_GRACE_S, code=ExitCode.OK)  # the file is final: leave even if a viewer lingers
    return ExitCode.OK


class Session:
    """A recorded ``.rrd`` read back: per entity path, its rows on the ``tick`` timeline.

    ``rows(path)`` counts temporal rows; ``column(path, component)`` lists a component's values
    (e.g. ``"Scalars:scalars"``, ``"Points3D:positions"``, ``"TextLog:text"``, or an AnyValues
    name such as ``"truth"``) in tick order; ``values(path)`` gives every row as
    ``(tick, {component: batch})``. ``views`` lists the views of the recording's blueprint.
    """

    def __init__(self, path: str) -> None:
        reader = rr.chunk.RrdReader(path)
        self.recordings = [(s.application_id, s.recording_id) for s in reader.recordings()]
        self.blueprints = [(s.application_id, s.recording_id) for s in reader.blueprints()]
        self._data: dict[str, list[tuple[int, dict]]] = {}
        for chunk in reader.stream().to_chunks():
            if chunk.is_static:
                continue
            batch = chunk.to_record_batch()
            ticks = batch.column("tick").to_pylist() if "tick" in batch.column_names else [None] * batch.num_rows
            skip = set(TIMELINES) | set(chunk.timeline_names)
            components = [c for c in batch.column_names if c not in skip and not c.startswith("rerun.")]
            columns = {c: batch.column(c).to_pylist() for c in components}
            rows = self._data.setdefault(chunk.entity_path, [])
            for i, tick in enumerate(ticks):
                rows.append((tick, {c: columns[c][i] for c in components if columns[c][i] is not None}))
        for rows in self._data.values():
            rows.sort(key=lambda row: -1 if row[0] is None else row[0])
        self.views = self._read_views(reader)

    @staticmethod
    def _read_views(reader) -> list[dict]:
        """``{"kind", "origin", "name"}`` of each view of the last blueprint in the file."""
        stores = reader.blueprints()
        if not stores:
            return []
        views: dict[str, dict] = {}
        for chunk in reader.stream(store=stores[-1]).to_chunks():
            parts = chunk.entity_path.strip("/").split("/")
            if len(parts) != 2 or parts[0] != "view":
                continue
            batch = chunk.to_record_batch()
            view = views.setdefault(parts[1], {"kind": None, "origin": None, "name": None})
            for key, column in (("kind", "ViewBlueprint:class_identifier"), ("origin", "ViewBlueprint:space_origin"),
                                ("name", "ViewBlueprint:display_name")):
                if column in batch.column_names:
                    values = [v for v in batch.column(column).to_pylist() if v]
                    if values:
                        view[key] = values[-1][0]
        return sorted(views.values(), key=lambda v: (str(v["kind"]), str(v["origin"])))

    @property
    def entities(self) -> list[str]:
        return sorted(self._data)

    def rows(self, path: str) -> int:
        return len(self._data.get(path, []))

    def ticks(self, path: str) -> list[int]:
        return [tick for tick, _ in self._data.get(path, [])]

    def column(self, path: str, component: str) -> list:
        return [values.get(component) for _, values in self._data.get(path, []) if component in values]

    def values(self, path: str) -> list[tuple[int, dict]]:
        """Every row of ``path`` in tick order: ``(tick, {component: its batch, a list})``."""
        return list(self._data.get(path, []))

    def children(self, prefix: str) -> list[str]:
        """The entity paths directly under ``prefix`` (e.g. ``"/fixes"``), sorted."""
        prefix = prefix.rstrip("/") + "/"
        return sorted({prefix + p[len(prefix):].split("/")[0] for p in self._data if p.startswith(prefix)})


def read_session(path: str) -> Session:
    """Read a recorded session back (no viewer, no extra dependencies)."""
    return Session(path)
