"""``swarm report SESSION.rrd``: a recorded run, read back (no re-run) and summarized.

The recorder logs every fix on ``/fixes/<robot>`` as float64 AnyValues (``FIX_FIELDS`` in
:mod:`services.recorder`) and each beacon's exact position on ``/world/beacons/<id>``, so the
report rebuilds the run's :class:`~swarm.core.evaluate.FixRecord` list exactly as the launcher's
summary holds it:

- :func:`load_fixes` gives the records, sorted by ``(tick, robot)`` like ``summary["fixes"]``;
- the per-robot table is :func:`swarm.core.evaluate.per_robot_table` of them, printed with
  :func:`swarm.core.evaluate.format_table`, the table ``swarm launch`` prints;
- ``--json PATH`` writes ``{"record", "run_id", "per_robot", "fixes"}``, ``fixes`` in the
  summary's format (``FixRecord.to_dict()``);
- ``--png PATH`` draws one figure of :data:`PNG_SIZE_PX` pixels (matplotlib, Agg backend, the
  ``report`` extra): error per fix per robot, error against the distance from the true
  position to the nearest beacon, and the arena (beacons, true and estimated positions); each
  robot in the colour the viewer gives it (:func:`services.recorder.robot_colours`).

This module never imports rerun: reading goes through :func:`services.recorder.read_session`.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from swarm.runtime.exits import ExitCode
from swarm.core.evaluate import FixRecord, format_table, per_robot_table
from swarm.runtime.process import writable_output

from services.recorder import Session, read_session, robot_colours

#: The figure: ``FIGURE_IN`` inches at ``FIGURE_DPI`` dots per inch, so 1500 x 500 pixels.
FIGURE_IN = (15.0, 5.0)
FIGURE_DPI = 100
PNG_SIZE_PX = (int(FIGURE_IN[0] * FIGURE_DPI), int(FIGURE_IN[1] * FIGURE_DPI))



class ReportError(Exception):
    """A recording that cannot be reported on (missing, unreadable, or without fixes)."""


def _one(batch, cast=None):
    """The single value of an AnyValues batch (a list), or None when the row has none."""
    if batch is None or batch == []:
        return None
    value = batch[0] if isinstance(batch, list) else batch
    return cast(value) if cast else value


def _vector(batch) -> tuple[float, ...] | None:
    return None if not batch else tuple(float(v) for v in batch)


def _matrix(batch) -> tuple[tuple[float, ...], ...] | None:
    if not batch:
        return None
    n = int(round(len(batch) ** 0.5))
    if n * n != len(batch):
        raise ReportError(f"a covariance of {len(batch)} values is not square")
    return tuple(tuple(float(v) for v in batch[i * n : (i + 1) * n]) for i in range(n))


def load_fixes(session: Session) -> list[FixRecord]:
    """Every fix of the recording, rebuilt from ``/fixes/<robot>``, sorted by (tick, robot)."""
    records = []
    for path in session.children("/fixes"):
        robot = path.rsplit("/", 1)[1]
        for tick, row in session.values(path):
            if "index" not in row:
                continue
            records.append(
                FixRecord(
                    robot=robot,
                    tick=int(tick),
                    index=_one(row.get("index"), int),
                    sim_time_s=_one(row.get("sim_time_s"), float),
                    method=_one(row.get("method"), str),
                    truth=_vector(row.get("truth")),
                    truth_heading_rad=_one(row.get("truth_heading_rad"), float),
                    estimate=_vector(row.get("estimate")),
                    heading_rad=_one(row.get("heading_rad"), float),
                    error_m=_one(row.get("error_m"), float),
                    heading_error_rad=_one(row.get("heading_error_rad"), float),
                    reason=_one(row.get("reason"), str),
                    covariance=_matrix(row.get("covariance")),
                )
            )
    return sorted(records, key=lambda r: (r.tick, r.robot))


def load_beacons(session: Session) -> dict[str, list[tuple[int, np.ndarray]]]:
    """Each beacon's positions over time: ``{id: [(tick, xyz), ...]}`` in tick order (float64
    where the recorder stored it exactly, else the float32 point)."""
    beacons = {}
    for path in session.children("/world/beacons"):
        rows = []
        for tick, row in session.values(path):
            position = row.get("position") or (row.get("Points3D:positions") or [None])[0]
            if position:
                rows.append((tick, np.asarray(position, dtype=float)))
        if rows:
            beacons[path.rsplit("/", 1)[1]] = rows
    return beacons


def beacons_at(beacons: dict[str, list[tuple[int, np.ndarray]]], tick: int) -> dict[str, np.ndarray]:
    """Where every beacon was at ``tick`` (its latest position logged at or before it)."""
    out = {}
    for bid, rows in beacons.items():
        known = [p for t, p in rows if t is None or t <= tick] or [rows[0][1]]
        out[bid] = known[-1]
    return out


def nearest_beacon_m(record: FixRecord, beacons: dict[str, list[tuple[int, np.ndarray]]]) -> float | None:
    """Distance from the fix's true position to the nearest beacon at its tick, metres."""
    where = beacons_at(beacons, record.tick)
    if not where:
        return None
    truth = np.asarray(record.truth, dtype=float)
    return float(min(np.linalg.norm(truth - p) for p in where.values()))


def run_id(session: Session) -> str | None:
    return session.recordings[0][1] if session.recordings else None


def plot(records: list[FixRecord], beacons: dict[str, list[tuple[int, np.ndarray]]], path: str | Path,
         title: str = "", agents=()) -> None:
    """Write the three-panel figure (:data:`PNG_SIZE_PX`) of ``records`` to ``path``; the robots
    in the viewer's colours, given every agent of the session (``agents``: also those without a
    fix, which still have their colour in the palette)."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.ticker import MaxNLocator
    except ImportError as exc:  # the optional extra
        raise ReportError("--png needs matplotlib: pip install 'rssi-swarm[report]'") from exc

    fig = Figure(figsize=FIGURE_IN, dpi=FIGURE_DPI)
    FigureCanvasAgg(fig)  # the Agg backend, without pyplot's global state
    per_fix, vs_distance, arena = fig.subplots(1, 3)
    robots = sorted({r.robot for r in records})
    # The viewer's colours: one palette, by robot.
    colours = {robot: tuple(c / 255.0 for c in rgb) for robot, rgb in robot_colours([*agents, *robots]).items()}
    for robot in robots:
        mine = [r for r in records if r.robot == robot and r.error_m is not None]
        colour = colours[robot]
        per_fix.plot([r.index for r in mine], [r.error_m for r in mine], "o-", color=colour, label=robot, ms=4)
        distances = [nearest_beacon_m(r, beacons) for r in mine]
        vs_distance.plot([d for d in distances if d is not None],
                         [r.error_m for r, d in zip(mine, distances) if d is not None],
                         "o", color=colour, label=robot, ms=4)
        if mine:
            truth = np.array([r.truth for r in mine])
            estimate = np.array([r.estimate for r in mine])
            arena.plot(truth[:, 0], truth[:, 1], "-", color=colour, lw=0.8, alpha=0.6)
            arena.plot(truth[:, 0], truth[:, 1], "o", color=colour, ms=4, label=f"{robot} true")
            arena.plot(estimate[:, 0], estimate[:, 1], "x", color=colour, ms=6, label=f"{robot} estimate")
            for t, e in zip(truth, estimate):
                arena.plot([t[0], e[0]], [t[1], e[1]], ":", color=colour, lw=0.8)
        failed = [r for r in records if r.robot == robot and r.error_m is None]
        if failed:
            per_fix.plot([r.index for r in failed], [0.0] * len(failed), "v", color=colour, ms=6,
                         label=f"{robot} failed")
    last = max((r.tick for r in records), default=0)
    for bid, position in sorted(beacons_at(beacons, last).items()):
        arena.plot(position[0], position[1], "s", color="k", ms=8)
        arena.annotate(bid, (position[0], position[1]), textcoords="offset points", xytext=(6, 6))
    per_fix.xaxis.set_major_locator(MaxNLocator(integer=True))
    per_fix.set(title="Error per fix", xlabel="fix index", ylabel="position error (m)")
    vs_distance.set(title="Error vs distance to the nearest beacon", xlabel="distance to nearest beacon (m)",
                    ylabel="position error (m)")
    arena.set(title="Arena (global frame; squares: beacons)", xlabel="x (m)", ylabel="y (m)")
    arena.set_aspect("equal", adjustable="datalim")
    for ax in (per_fix, vs_distance, arena):
        ax.grid(True, alpha=0.3)
        if robots:
            ax.legend(fontsize="small")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(str(path), dpi=FIGURE_DPI, format="png")  # no bbox_inches: the size stays exact


def report(record: str | Path, json_path: str | Path | None = None, png_path: str | Path | None = None,
           out=None) -> int:
    """The ``swarm report`` command: print the per-robot table (to ``out``, default stdout),
    write the JSON and the PNG; raises :class:`ReportError` for a file it cannot read."""
    out = sys.stdout if out is None else out
    record = Path(record)
    for path, option in ((json_path, "--json"), (png_path, "--png")):
        if path is not None:
            writable_output(path, option)  # before the reading, not after it
    if not record.is_file():
        raise ReportError(f"{record}: no such file")
    try:
        session = read_session(str(record))
    except Exception as exc:  # rerun raises several kinds for a file that is not a recording
        raise ReportError(f"{record}: cannot read it as a recording: {exc}") from exc
    records = load_fixes(session)
    if not records:
        raise ReportError(f"{record}: the recording holds no fixes (a run stopped before its first, or a recorder killed early)")
    rows = per_robot_table(records)
    rid = run_id(session)
    print(format_table(rows), file=out)
    failed = sum(1 for r in records if r.error_m is None)
    print(f"swarm: run {rid}: {len(records)} fixes ({failed} failed) read from {record}", file=out)
    if json_path is not None:
        document = {"record": str(record), "run_id": rid, "per_robot": rows, "fixes": [r.to_dict() for r in records]}
        Path(json_path).write_text(json.dumps(document, indent=2) + "\n")
    if png_path is not None:
        agents = [path.rsplit("/", 1)[1] for path in session.children("/world/robots")]
        plot(records, load_beacons(session), png_path, title=f"run {rid}: {record.name}", agents=agents)
    return ExitCode.OK
