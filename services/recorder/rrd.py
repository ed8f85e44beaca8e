"""The ``.rrd`` side of the recorder, and the only module of the project that imports rerun.

Three parts, in this order: the layout a session opens with (:func:`blueprint`, one
:mod:`rerun.blueprint` sent once; styling is the blueprint's: each robot's colour, every size and
label rule are visualizer overrides on the entity they style, never extra logged data); the log
calls a run turns into (:class:`Recorder`, and the streams it writes to); and a recording read
back (:class:`Session`, :func:`read_session`). Entity paths are listed in
:mod:`services.recorder`.
"""

from __future__ import annotations

import time

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from services.recorder.drawing import (
    ARROW_M,
    BEACON_COLOUR,
    BEACON_RADIUS_M,
    CHANNEL_COLOURS,
    ESTIMATE_RADIUS_M,
    LINK_COLOUR,
    LINK_RADIUS_M,
    TRUTH_RADIUS_M,
    covariance_ellipse,
    error_strips,
    faded,
    heading_vector,
    robot_colours,
    to_db,
    view_bounds,
)
from swarm.core.evaluate import FixRecord, ScoredFixes
from swarm.core.messages import END_STATES, RADIO_OFF, Inbox

APP_ID = "rssi-swarm"
#: Keep every this many ticks of a robot's path in its trail, and that many points at most (the
#: last 4 s at a 10 ms tick: the recent path, not every waypoint of the run).
TRAIL_EVERY = 5
TRAIL_POINTS = 80
#: The packets heard so far are logged once per this much simulated time.
PACKET_WINDOW_S = 1.0
#: Rows are gathered into chunks over this many wall seconds: true poses by the recorder (sent
#: as columns), every other log call by the file stream's batcher (rerun's default is 200 ms).
#: Fewer, larger chunks make a smaller file and a cheaper finalize; a live viewer sees the truth
#: at most this late.
CHUNK_S = 1.0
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


# --- the layout ---------------------------------------------------------------------------------

#: Default framing (low and high floor corner, metres) before any robot is known.
EMPTY_BOUNDS = (np.array([-1.0, -1.0]), np.array([5.0, 5.0]))


def robot_overrides(rid: str, colour) -> dict:
    """One robot's styling in a spatial view: its colour on every entity it has; the true pose
    large and labelled, the estimate smaller, the trail faint."""
    base = f"/world/robots/{rid}"
    return {
        f"{base}/truth": rr.Points3D.from_fields(colors=[colour], radii=[TRUTH_RADIUS_M], labels=[rid],
                                                 show_labels=True).visualizer(),
        f"{base}/truth/heading": rr.Arrows3D.from_fields(colors=[colour], radii=[0.02]).visualizer(),
        f"{base}/estimate": rr.Points3D.from_fields(colors=[faded(colour, 200)], radii=[ESTIMATE_RADIUS_M]).visualizer(),
        f"{base}/estimate/heading": rr.Arrows3D.from_fields(colors=[faded(colour, 200)], radii=[0.012]).visualizer(),
        f"{base}/error": rr.LineStrips3D.from_fields(colors=[colour], radii=[0.012]).visualizer(),
        f"{base}/uncertainty": rr.Ellipsoids3D.from_fields(colors=[faded(colour, 110)], line_radii=[0.006],
                                                               fill_mode="transparentfillmajorwireframe").visualizer(),
        f"{base}/trail": rr.LineStrips3D.from_fields(colors=[faded(colour, 90)], radii=[0.008]).visualizer(),
    }


def spatial_overrides(agents, beacons) -> dict:
    overrides = {f"/world/beacons/{bid}": rr.Points3D.from_fields(colors=[BEACON_COLOUR], radii=[BEACON_RADIUS_M],
                                                                  show_labels=True).visualizer()
                 for bid in beacons}
    for rid, colour in robot_colours(agents).items():
        overrides.update(robot_overrides(rid, colour))
    return overrides


def framing(beacons: dict, poses) -> tuple[np.ndarray, np.ndarray]:
    """The floor box both spatial views are framed to: beacons and robots, 1.5 m around."""
    points = [np.asarray(p, dtype=float)[:2] for p in [*beacons.values(), *poses]]
    return view_bounds(np.array(points)) if points else EMPTY_BOUNDS


def map_view(overrides: dict, low: np.ndarray, high: np.ndarray) -> rrb.Spatial3DView:
    """The arena seen from straight above (the swarm is planar), +y up, a 1 m floor grid."""
    centre = (low + high) / 2.0
    height = 1.15 * float((high - low).max())  # the whole box in the viewer's field of view
    eye = rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=[centre[0], centre[1] - 0.01, height],
                            look_target=[centre[0], centre[1], 0.0], eye_up=[0.0, 1.0, 0.0])
    return rrb.Spatial3DView(origin="/world", name="Map, top-down (grid 1 m)", eye_controls=eye,
                             line_grid=rrb.LineGrid3D(visible=True, spacing=1.0), overrides=overrides)


def perspective_view(overrides: dict, low: np.ndarray, high: np.ndarray) -> rrb.Spatial3DView:
    """The same scene in 3D from the south-west, to see fixes off the floor (their drop lines)."""
    centre = (low + high) / 2.0
    span = float((high - low).max())
    eye = rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=[centre[0] - 0.35 * span, centre[1] - 1.0 * span, 0.75 * span],
                            look_target=[centre[0], centre[1], 0.0], eye_up=[0.0, 0.0, 1.0])
    return rrb.Spatial3DView(origin="/world", name="3D (off-plane fixes)", eye_controls=eye,
                             line_grid=rrb.LineGrid3D(visible=True, spacing=1.0), overrides=overrides)


def per_robot_series(origin: str, name: str, agents, points: bool) -> rrb.TimeSeriesView:
    """A plot of one series per robot under ``origin``, each in the robot's colour."""
    overrides = {}
    for rid, colour in robot_colours(agents).items():
        styles = [rr.SeriesLines.from_fields(colors=[colour], names=[rid], widths=[1.5]).visualizer()]
        if points:
            styles.append(rr.SeriesPoints.from_fields(colors=[colour], names=[rid], marker_sizes=[3.0]).visualizer())
        overrides[f"{origin}/{rid}"] = styles
    return rrb.TimeSeriesView(origin=origin, name=name, overrides=overrides,
                              plot_legend=rrb.PlotLegend(rrb.Corner2D.LeftTop))


def rssi_views(rssi_robot: str | None, rssi_unit: str) -> list:
    """What ``rssi_robot`` heard: mean RSSI per channel (dB, a colour per channel) and the
    packets heard from each sender so far (the slope is its packet rate: a link's quality)."""
    who = rssi_robot or "no robot"
    origin = f"/metrics/rssi/{rssi_robot}" if rssi_robot else "/metrics/rssi"
    channels = {f"{origin}/ch{k}": rr.SeriesPoints.from_fields(colors=[colour], names=[f"ch {k}"],
                                                                marker_sizes=[1.5]).visualizer()
                for k, colour in enumerate(CHANNEL_COLOURS, start=1)}
    rssi = rrb.TimeSeriesView(origin=origin, name=f"RSSI heard by {who} ({rssi_unit}), per channel",
                              overrides=channels, plot_legend=rrb.PlotLegend(rrb.Corner2D.LeftTop))
    packets_origin = f"/metrics/packets/{rssi_robot}" if rssi_robot else "/metrics/packets"
    packets = rrb.TimeSeriesView(origin=packets_origin, name=f"Packets heard by {who}, per sender (total)",
                                 plot_legend=rrb.PlotLegend(rrb.Corner2D.LeftTop))
    return [rssi, packets]


def tables() -> list:
    """The event log (time, level and text: the entity column would take the text's width) and
    the table of fixes (``/tables/fixes``, rounded for reading; ``/fixes`` keeps them exact)."""
    columns = rrb.TextLogColumns(timeline_columns=[rrb.encodings.TimelineColumn("sim_time")],
                                 text_log_columns=[rrb.encodings.TextLogColumn(kind) for kind in
                                                   (rrb.encodings.TextLogColumnKind.LogLevel,
                                                    rrb.encodings.TextLogColumnKind.Body)])
    events = rrb.TextLogView(origin="/events", name="Events", columns=columns)
    fixes = rrb.DataframeView(origin="/tables/fixes", name="Fixes",
                              query=rrb.archetypes.DataframeQuery(timeline="sim_time"))
    return [events, fixes]


def blueprint(agents=(), beacons=None, poses=(), rssi_robot: str | None = None, rssi_unit: str = "dB") -> rrb.Blueprint:
    """The layout a session opens with, framed to ``beacons`` (``{id: xyz}``) and ``poses``.

    Top: the map (top-down), the 3D view, and plots over sim time: every robot's position error
    and fixes done (one colour per robot, :func:`~services.recorder.drawing.robot_colours` of
    ``agents``), the RSSI ``rssi_robot`` heard per channel in ``rssi_unit`` and the packets per
    second it heard per sender. Bottom: the event log and the table of fixes. Side panels start
    collapsed; the time panel shows ``sim_time``.
    """
    beacons = beacons or {}
    low, high = framing(beacons, poses)
    overrides = spatial_overrides(agents, beacons)
    plots = rrb.Vertical(
        per_robot_series("/metrics/error", "Position error per fix (m)", agents, points=True),
        per_robot_series("/metrics/fixes", "Fixes done (count)", agents, points=False),
        *rssi_views(rssi_robot, rssi_unit),
    )
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(map_view(overrides, low, high), perspective_view(overrides, low, high), plots,
                           column_shares=[5, 4, 4]),
            rrb.Horizontal(*tables(), column_shares=[1, 1]),
            row_shares=[5, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        # Following: a finished session opens at its end (press play to watch it from the start),
        # a live one shows the latest tick.
        rrb.TimePanel(timeline="sim_time", state="collapsed", play_state="following"),
    )


# --- the log calls ------------------------------------------------------------------------------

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


def table_row(record: FixRecord) -> dict:
    """A fix as the Fixes table shows it: robot, index, error (cm), estimate (cm) and heading
    error (degrees) rounded to whole units (the radio's noise is centimetres at best), whether
    an ellipse is drawn, or why it failed; ``/fixes/<id>`` keeps the exact values."""
    row = {"robot": record.robot, "fix": int(record.index)}
    if record.estimate is None:
        row["failed"] = str(record.reason)
        return row
    row["error_cm"] = int(round(100 * record.error_m))
    for axis, value in zip("xyz", record.estimate):
        row[f"{axis}_cm"] = int(round(100 * value))
    if record.heading_error_rad is not None:
        row["heading_err_deg"] = int(round(np.degrees(record.heading_error_rad)))
    # Not named "covariance": an AnyValues name has one type in a recording (/fixes has floats).
    row["ellipse"] = "yes" if record.covariance is not None else "none"
    return row


class Recorder:
    """Turns the run's messages into Rerun log calls."""

    def __init__(self, rec: rr.RecordingStream, dt_s: float, rssi_robot: str | None = None,
                 rssi_unit: str = "dB") -> None:
        self.rec = rec
        #: Whose RSSI is logged: this robot, or (None) the first agent the first truth names.
        self.rssi_robot = rssi_robot
        #: ``"dB"``: readings are linear power, plotted as 10 log10; ``"dBm"``: plotted as they are.
        self.rssi_unit = rssi_unit
        self.dt_s = dt_s
        self.scored = ScoredFixes(keep_records=False)  # the medium's scored fixes: each logged once
        self.trails: dict[str, list[list[float]]] = {}
        self.beacons: dict[str, np.ndarray] = {}
        #: Scored fixes the medium's final status says it published, per robot.
        self.announced: dict[str, int] = {}
        self.finished = False
        self.blueprint_sent = False
        self._fixes_done: dict[str, int] = {}
        self._said_no_covariance: set[str] = set()
        self._packets: dict[str, int] = {}
        self._packet_window_start: int | None = None
        self._truth_ticks: dict[str, list[int]] = {}
        self._truth_poses: dict[str, list[np.ndarray]] = {}
        self._truth_sent_at = time.monotonic()
        self._last_truth = -1
        self._where: dict[str, np.ndarray] = {}  # each robot's latest true position
        self._links: dict[tuple[str, str], int] = {}  # data messages delivered per link, so far

    @property
    def last_tick(self) -> int:
        """The last tick whose truth was logged (0 before any)."""
        return max(self._last_truth, 0)

    def at(self, tick: int) -> None:
        self.rec.set_time("tick", sequence=tick)
        self.rec.set_time("sim_time", duration=tick * self.dt_s)

    def send_blueprint(self, agents=(), poses=()) -> None:
        """Send :func:`blueprint` (once) as the active and default layout."""
        if not self.blueprint_sent:
            self.blueprint_sent = True
            layout = blueprint(agents, self.beacons, poses, self.rssi_robot, self.rssi_unit)
            self.rec.send_blueprint(layout, make_active=True, make_default=True)

    def truth(self, tick: int, ids, roles, poses: np.ndarray) -> None:
        if tick <= self._last_truth:  # sent again after a reconnection: already logged
            return
        self._last_truth = tick
        agents = [rid for rid, role in zip(ids, roles) if not role.startswith("beacon")]
        if self.rssi_robot is None:
            named = [rid for rid, role in zip(ids, roles) if role == "agent"]
            self.rssi_robot = named[0] if named else (ids[0] if ids else None)
        self.at(tick)
        for rid, role, pose in zip(ids, roles, poses):
            self._where[rid] = pose[:3]
            if role.startswith("beacon"):
                self._beacon(rid, role, pose)
                continue
            self._truth_ticks.setdefault(rid, []).append(tick)
            self._truth_poses.setdefault(rid, []).append(pose)
            if tick % TRAIL_EVERY == 0:
                trail = self.trails.setdefault(rid, [])
                trail.append([float(v) for v in pose[:3]])
                del trail[:-TRAIL_POINTS]
        self.send_blueprint(agents, [p for p, role in zip(poses, roles) if not role.startswith("beacon")])
        if time.monotonic() - self._truth_sent_at >= CHUNK_S:
            self.flush_truth()

    def _beacon(self, rid: str, role: str, pose: np.ndarray) -> None:
        """Log a beacon's position when it is new or has moved."""
        if rid in self.beacons and np.array_equal(self.beacons[rid], pose):
            return
        self.beacons[rid] = pose
        self.rec.log(f"/world/beacons/{rid}", rr.Points3D([pose[:3]], labels=[f"{rid} ({role})"]),
                     rr.AnyValues(position=np.asarray(pose[:3], dtype=np.float64), role=role))

    def scored_fix(self, record: FixRecord) -> None:
        """Log a fix the medium scored, once (a record sent again after a reconnection is not)."""
        if self.scored.add(record):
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
            self.rec.send_columns(f"{base}/truth", indexes=indexes, columns=rr.Points3D.columns(positions=poses[:, :3]))
            vectors = heading_vectors(poses[:, 3])
            self.rec.send_columns(f"{base}/truth/heading", indexes=indexes,
                                  columns=rr.Arrows3D.columns(origins=poses[:, :3], vectors=vectors))
            ticks.clear()
            self._truth_poses[rid].clear()

    def rx(self, robot: str, inbox: Inbox) -> None:
        """Log what the RSSI robot heard during the tick before ``inbox.tick``: the mean RSSI on
        the channel it listened to (:attr:`rssi_unit`) and, every :data:`PACKET_WINDOW_S`, the
        packets heard from each sender so far; inboxes of other robots are ignored."""
        if robot != self.rssi_robot or inbox.tick < 1:
            return
        self._count_packets(robot, inbox)
        readings = np.asarray(inbox.readings, dtype=float)
        readings = readings[np.isfinite(readings)]
        if inbox.channel == RADIO_OFF or readings.size == 0:
            return
        level = to_db(float(readings.mean()), self.rssi_unit)
        if level is not None:
            self.at(inbox.tick - 1)
            self.rec.log(f"/metrics/rssi/{robot}/ch{inbox.channel}", rr.Scalars(level))

    def _count_packets(self, robot: str, inbox: Inbox) -> None:
        tick = inbox.tick - 1
        if self._packet_window_start is None:
            self._packet_window_start = tick
        for source in inbox.sources:
            self._packets[source.sender] = self._packets.get(source.sender, 0) + source.count
        window_ticks = max(1, int(round(PACKET_WINDOW_S / self.dt_s)))
        if tick - self._packet_window_start + 1 >= window_ticks:
            self.at(tick)
            for sender, count in sorted(self._packets.items()):
                self.rec.log(f"/metrics/packets/{robot}/{sender}", rr.Scalars(float(count)))
            self._packet_window_start = tick + 1

    def fix(self, record: FixRecord) -> None:
        self.at(record.tick)
        robot = record.robot
        base = f"/world/robots/{robot}"
        self.rec.log(f"/fixes/{robot}", rr.AnyValues(**fix_values(record)))
        self.rec.log("/tables/fixes", rr.AnyValues(**table_row(record)))
        if record.estimate is None:
            self.rec.log("/events", rr.TextLog(f"{robot}: fix {record.index} failed: {record.reason}", level="WARN"))
            return
        self._fixes_done[robot] = self._fixes_done.get(robot, 0) + 1
        self.rec.log(f"/metrics/fixes/{robot}", rr.Scalars(float(self._fixes_done[robot])))
        self.rec.log(f"/metrics/error/{robot}", rr.Scalars(record.error_m))
        self.rec.log(f"{base}/estimate", rr.Points3D([record.estimate]))
        self.rec.log(f"{base}/estimate/heading",
                     rr.Arrows3D(origins=[record.estimate], vectors=[heading_vector(record.heading_rad)]))
        self.rec.log(f"{base}/error", rr.LineStrips3D(error_strips(record.truth, record.estimate)))
        self._uncertainty(record)
        trail = self.trails.get(robot, [])[-TRAIL_POINTS:] + [list(record.truth)]
        self.rec.log(f"{base}/trail", rr.LineStrips3D([trail]))

    def _uncertainty(self, record: FixRecord) -> None:
        """The 2-sigma ellipse of a fix with a covariance; for a localizer without one, nothing
        is drawn, and the event log says so once per robot."""
        base = f"/world/robots/{record.robot}"
        if record.covariance is not None:
            half, quat = covariance_ellipse(np.array(record.covariance))
            self.rec.log(f"{base}/uncertainty", rr.Ellipsoids3D(centers=[record.estimate], half_sizes=[half],
                                                                  quaternions=[quat]))
        elif record.robot not in self._said_no_covariance:
            self._said_no_covariance.add(record.robot)
            self.rec.log("/events", rr.TextLog(f"{record.robot}: localizer {record.method!r} reports no covariance:"
                                               " no uncertainty ellipse is drawn (the error line is the truth)",
                                               level="INFO"))

    def event(self, event: dict) -> None:
        self.at(event["tick"])
        level = "WARN" if event["kind"] in ("robot-lost", "incomplete", "aborted") else "INFO"
        self.rec.log("/events", rr.TextLog(f"[{event['kind']}] {event['robot']}: {event['text']}", level=level))
        for kind, count in (event.get("rejections") or {}).items():
            self.rec.log(f"/metrics/rejections/{event['robot']}/{kind}", rr.Scalars(float(count)))

    def status(self, status: dict) -> None:
        if status["links"]:
            self.links(status["tick"], status["links"])
        if status["state"] in END_STATES:
            self.finished = True
            self.announced = status["scored"]

    def links(self, tick: int, links: dict[tuple[str, str], int]) -> None:
        """Who heard whom: every link that delivered data messages since the last status, drawn
        from sender to receiver where they stand, and the messages each link delivered so far."""
        grown = sorted(link for link, n in links.items() if n > self._links.get(link, 0))
        self._links.update(links)
        if not grown:
            return
        self.at(tick)
        strips = [[self._where[s].tolist(), self._where[r].tolist()] for s, r in grown if s in self._where and r in self._where]
        self.rec.log("/world/links", rr.LineStrips3D(strips, colors=[LINK_COLOUR], radii=[LINK_RADIUS_M]))
        for sender, receiver in grown:
            self.rec.log(f"/metrics/messages/{receiver}/{sender}", rr.Scalars(float(links[sender, receiver])))

    def complete(self) -> bool:
        """True once the final status is in and every scored fix it announces has been logged."""
        return self.finished and self.scored.complete(self.announced)


def heading_vectors(headings: np.ndarray) -> np.ndarray:
    """Arrows along ``headings`` (radians), n x 3, as :func:`~services.recorder.drawing.heading_vector`."""
    headings = np.asarray(headings, dtype=float)
    return ARROW_M * np.stack([np.cos(headings), np.sin(headings), np.zeros(len(headings))], axis=1)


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
    ``disconnect()`` and :func:`~services.recorder.finalize.finalize_recording` finish the file."""
    rec = rr.RecordingStream(APP_ID, recording_id=run, batcher_config=rr.ChunkBatcherConfig(flush_tick=CHUNK_S))
    rec.set_sinks(rr.FileSink(output, write_footer=False))
    return rec


def open_viewer_stream(run: str, url: str) -> rr.RecordingStream:
    """The same recording streamed live to a viewer: a stream of its own, so that a viewer that
    is slow or gone can never hold up finalizing the file."""
    rec = rr.RecordingStream(APP_ID, recording_id=run)
    rec.set_sinks(rr.GrpcSink(url))
    return rec


# --- a recording read back ----------------------------------------------------------------------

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
