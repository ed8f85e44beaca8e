"""The recorder: the only process that imports rerun. Writes a run to one ``.rrd`` file.

It subscribes to truth, poses, events and status and logs them on two timelines, ``sim_time``
(seconds of simulated time) and ``tick``. Entity paths:

==========================================  ==================================================
``/world/beacons/<id>``                     Points3D, a beacon's true position, labelled
``/world/robots/<id>/truth``                Points3D, true position, every tick
``/world/robots/<id>/truth/heading``        Arrows3D, true heading, every tick
``/world/robots/<id>/trail``                LineStrips3D, the path so far, at each fix
``/world/robots/<id>/estimate``             Points3D, each fix's estimated position
``/world/robots/<id>/estimate/heading``     Arrows3D, each fix's estimated heading
``/world/robots/<id>/error``                LineStrips3D, truth to estimate, at each fix
``/world/robots/<id>/uncertainty``          Ellipsoids3D, 2-sigma ellipse (fixes with covariance)
``/metrics/error/<id>``                     Scalars, position error of each fix, metres
``/metrics/rejections/<kind>``              Scalars, input rejected by the medium, at the end
``/events``                                 TextLog: start, robots lost, finish, rejections
==========================================  ==================================================

All positions are in the beacons' global frame (A at the origin, B on +x).
"""

from __future__ import annotations

import time

import numpy as np
import rerun as rr

from swarm import codec
from swarm.bus import Bus, BusConfig, BusError
from swarm.evaluate import FixRecord, FixScorer
from swarm.keys import Keys
from swarm.process import Mailbox, setup_logging, stop_on_signals

APP_ID = "rssi-swarm"
EXIT_OK, EXIT_BUS = 0, 6
ARROW_M = 0.3
#: Keep every this many ticks of a robot's path in its trail.
TRAIL_EVERY = 5
#: On shutdown, wait at most this long for fixes the medium counted but that have not arrived.
DRAIN_TIMEOUT_S = 3.0


def heading_vector(heading: float) -> list[float]:
    return [ARROW_M * float(np.cos(heading)), ARROW_M * float(np.sin(heading)), 0.0]


def covariance_ellipse(covariance: np.ndarray) -> tuple[list[float], list[float]]:
    """2-sigma half sizes and the rotation (xyzw quaternion about z) of the xy covariance."""
    values, vectors = np.linalg.eigh(np.asarray(covariance)[:2, :2])
    half = 2.0 * np.sqrt(np.maximum(values, 0.0))
    angle = float(np.arctan2(vectors[1, 1], vectors[0, 1]))  # the major axis (largest value)
    return [float(half[1]), float(half[0]), 0.01], [0.0, 0.0, float(np.sin(angle / 2)), float(np.cos(angle / 2))]


class Recorder:
    """Turns the run's messages into Rerun log calls."""

    def __init__(self, rec: rr.RecordingStream, dt_s: float) -> None:
        self.rec = rec
        self.dt_s = dt_s
        self.scorer = FixScorer(dt_s)
        self.trails: dict[str, list[list[float]]] = {}
        self.beacons: dict[str, np.ndarray] = {}
        self.expected: dict[str, int] = {}
        self.finished = False

    def at(self, tick: int) -> None:
        self.rec.set_time("tick", sequence=tick)
        self.rec.set_time("sim_time", duration=tick * self.dt_s)

    def truth(self, tick: int, ids, roles, poses: np.ndarray) -> None:
        self.at(tick)
        for rid, role, pose in zip(ids, roles, poses):
            if role.startswith("beacon"):
                if rid not in self.beacons or not np.array_equal(self.beacons[rid], pose):
                    self.beacons[rid] = pose
                    label = f"{rid} ({role})"
                    self.rec.log(f"/world/beacons/{rid}", rr.Points3D([pose[:3]], labels=[label], radii=[0.2]))
                continue
            base = f"/world/robots/{rid}"
            self.rec.log(f"{base}/truth", rr.Points3D([pose[:3]], radii=[0.1]))
            self.rec.log(f"{base}/truth/heading", rr.Arrows3D(origins=[pose[:3]], vectors=[heading_vector(pose[3])]))
            if tick % TRAIL_EVERY == 0:
                self.trails.setdefault(rid, []).append([float(v) for v in pose[:3]])
        for record in self.scorer.add_truth(tick, ids, poses):
            self.fix(record)

    def pose(self, report) -> None:
        for record in self.scorer.add_pose(report):
            self.fix(record)

    def fix(self, record: FixRecord) -> None:
        self.at(record.tick)
        base = f"/world/robots/{record.robot}"
        if record.estimate is None:
            self.rec.log("/events", rr.TextLog(f"{record.robot}: fix {record.index} failed: {record.reason}", level="WARN"))
            return
        self.rec.log(f"{base}/estimate", rr.Points3D([record.estimate], radii=[0.08]))
        self.rec.log(f"{base}/estimate/heading", rr.Arrows3D(origins=[record.estimate], vectors=[heading_vector(record.heading_rad)]))
        self.rec.log(f"{base}/error", rr.LineStrips3D([[record.truth, record.estimate]]))
        self.rec.log(f"/metrics/error/{record.robot}", rr.Scalars(record.error_m))
        if record.covariance is not None:
            half, quat = covariance_ellipse(np.array(record.covariance))
            self.rec.log(f"{base}/uncertainty", rr.Ellipsoids3D(centers=[record.estimate], half_sizes=[half], quaternions=[quat]))
        trail = self.trails.get(record.robot, []) + [list(record.truth)]
        self.rec.log(f"{base}/trail", rr.LineStrips3D([trail]))

    def event(self, event: dict) -> None:
        self.at(event["tick"])
        level = "WARN" if event["kind"] in ("robot-lost", "aborted") else "INFO"
        self.rec.log("/events", rr.TextLog(f"[{event['kind']}] {event['robot']}: {event['text']}", level=level))
        for kind, count in (event.get("rejections") or {}).items():
            self.rec.log(f"/metrics/rejections/{kind}", rr.Scalars(float(count)))

    def status(self, status: dict) -> None:
        if status["state"] in ("finished", "aborted"):
            self.finished = True
            self.expected = status["fixes"]

    def complete(self) -> bool:
        """True when every fix the medium counted has been logged."""
        return self.finished and all(self.scorer.scored(r) >= n for r, n in self.expected.items())


def run_recorder(run: str, bus_config: BusConfig, output: str, dt_s: float, viewer_urls: list[str] = ()) -> int:
    """Record run ``run`` into ``output`` (and stream to the Rerun viewers at ``viewer_urls``)."""
    log = setup_logging("recorder")
    keys = Keys(run)
    mailbox = Mailbox()
    stop_on_signals(mailbox)
    rec = rr.RecordingStream(APP_ID, recording_id=run)
    sinks = [rr.FileSink(output)] + [rr.GrpcSink(url) for url in viewer_urls]
    rec.set_sinks(*sinks)
    recorder = Recorder(rec, dt_s)
    try:
        bus = Bus(bus_config)
    except BusError as exc:
        log.error("%s", exc)
        return EXIT_BUS
    counts = {"rejected": 0}
    try:
        with bus:
            post = mailbox.post
            bus.subscribe(keys.truth, lambda _k, p: post("truth", p))
            bus.subscribe(keys.pose("*"), lambda _k, p: post("pose", p))
            bus.subscribe(keys.event("*"), lambda _k, p: post("event", p))
            bus.subscribe(keys.status, lambda _k, p: post("status", p))
            bus.subscribe(keys.control, lambda _k, p: post("control", p))
            bus.serve(keys.introspect("recorder"), lambda _k: codec.encode_names("introspect", bus.subscriptions))
            bus.declare_token(keys.alive("service", "recorder"))
            log.info("recording to %s", output)
            stop_at = None
            while stop_at is None or (time.monotonic() < stop_at and not recorder.complete()):
                item = mailbox.take(0.2)
                if item is None:
                    continue
                kind, payload = item
                if kind == "signal" or kind == "control":
                    stop_at = stop_at or time.monotonic() + DRAIN_TIMEOUT_S
                    continue
                try:
                    if kind == "truth":
                        recorder.truth(*codec.decode_truth(payload))
                    elif kind == "pose":
                        recorder.pose(codec.decode_pose(payload))
                    elif kind == "event":
                        recorder.event(codec.decode_event(payload))
                    elif kind == "status":
                        recorder.status(codec.decode_status(payload))
                except codec.CodecError as exc:
                    counts["rejected"] += 1
                    log.warning("rejected %s payload: %s", kind, exc)
            for item in mailbox.drain():  # what arrived while finishing
                if item[0] == "pose":
                    try:
                        recorder.pose(codec.decode_pose(item[1]))
                    except codec.CodecError:
                        counts["rejected"] += 1
    finally:
        rec.flush()
        rec.disconnect()
    log.info("wrote %s (%d fixes)", output, len(recorder.scorer.records))
    return EXIT_OK


class Session:
    """A recorded ``.rrd`` read back: per entity path, its rows on the ``tick`` timeline.

    ``rows(path)`` counts temporal rows; ``column(path, component)`` lists a component's values
    (e.g. ``"Scalars:scalars"``, ``"Points3D:positions"``, ``"TextLog:text"``) in tick order.
    """

    def __init__(self, path: str) -> None:
        reader = rr.chunk.RrdReader(path)
        self.recordings = [(s.application_id, s.recording_id) for s in reader.recordings()]
        self._data: dict[str, list[tuple[int, dict]]] = {}
        for chunk in reader.stream().to_chunks():
            if chunk.is_static:
                continue
            batch = chunk.to_record_batch()
            ticks = batch.column("tick").to_pylist() if "tick" in batch.column_names else [None] * batch.num_rows
            components = [c for c in batch.column_names if ":" in c and not c.startswith("rerun.")]
            columns = {c: batch.column(c).to_pylist() for c in components}
            rows = self._data.setdefault(chunk.entity_path, [])
            for i, tick in enumerate(ticks):
                rows.append((tick, {c: columns[c][i] for c in components}))
        for rows in self._data.values():
            rows.sort(key=lambda row: -1 if row[0] is None else row[0])

    @property
    def entities(self) -> list[str]:
        return sorted(self._data)

    def rows(self, path: str) -> int:
        return len(self._data.get(path, []))

    def ticks(self, path: str) -> list[int]:
        return [tick for tick, _ in self._data.get(path, [])]

    def column(self, path: str, component: str) -> list:
        return [values.get(component) for _, values in self._data.get(path, []) if component in values]


def read_session(path: str) -> Session:
    """Read a recorded session back (no viewer, no extra dependencies)."""
    return Session(path)
