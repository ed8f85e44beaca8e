"""Reproduce the seed paper's three experiments in the batch simulator.

Lentzas & Vrakas, "From Robot Self-Localization to Global-Localization: An RSSI Based
Approach" (AREA 2023), section "Experimental Results":

- noise sweep (``paper-noise``): one robot, 10 fixes with random moves, noise 0 and 10..50 %;
- distance (``paper-distance``): the robot walks away from beacons A and B along their
  perpendicular bisector, 10 fixes per stop, 10 % noise;
- swarm (``paper-swarm``): three static robots (far, near two beacons, near all three),
  10 fixes each, 10 % noise, with and without cross-talk (chatter).

Each experiment is run ``--runs`` times with seeds ``seed, seed + 1, ...`` (override ``seed=``)
and the fixes are pooled. Every row gives the mean position error (the paper's metric), the
RMSE, the number of fixes behind them, the paper's figure where it gives one, and the
robot-only Cramer-Rao bound (planar) at the robot's true positions, combined over the fixes in
quadrature (RMS), which is the floor for the RMSE of an unbiased estimator of the averaged
readings.

    python tools/reproduce_paper.py [--runs N] [--seed S] [--jobs J] [--json PATH] [--plots DIR]

``--plots DIR`` also writes the paper's two figures as PNGs (matplotlib, the ``report`` extra):
``DIR/noise.png`` (mean error per noise level) and ``DIR/distance.png`` (mean error per distance),
ours with the standard error of the mean and the CRLB, the paper's reported values marked beside.

The row functions (:func:`noise_rows`, :func:`distance_rows`, :func:`swarm_rows`) are pure
apart from the simulation work and importable; :func:`main` is the only place that parses
arguments or prints.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache

import numpy as np

from swarm.core.scenario import BEACON_ROLE_NAMES, Scenario, load_scenario, signal_model
from swarm.core.crlb import crlb
from swarm.core.evaluate import FixRecord
from swarm.core.geometry import beacon_frame
from swarm.runtime.process import output_path
from swarm.core.sim import run_batch

NOISE_SCENARIO = "paper-noise"
DISTANCE_SCENARIO = "paper-distance"
SWARM_SCENARIO = "paper-swarm"

#: Noise levels of the sweep: 0 (the paper's noiseless check), then the paper's 10..50 %.
SIGMAS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
#: The paper's figures for the noise sweep, where its text gives a number (metres).
PAPER_NOISE_M = {0.0: 0.0, 0.1: 0.6, 0.2: 1.4}
#: Runs per experiment by default: about 25 s on 2 cores (the distance walk alone is 160 fixes).
DEFAULT_RUNS = 6
#: The paper's figure closest to the beacons in the distance experiment (metres).
PAPER_DISTANCE_CLOSE_M = 0.1


# --- running -----------------------------------------------------------------------------------


def _run_one(task: tuple[str, tuple[str, ...]]) -> list[FixRecord]:
    name, overrides = task
    return run_batch(load_scenario(name, overrides=overrides)).fixes


def run_many(tasks: Sequence[tuple[str, Sequence[str]]], jobs: int = 1) -> list[list[FixRecord]]:
    """Fixes of each ``(scenario, overrides)`` task, in task order; ``jobs > 1`` uses processes.

    Every task is deterministic (its seed is in its overrides), so the result does not depend
    on ``jobs``.
    """
    tasks = [(name, tuple(overrides)) for name, overrides in tasks]
    if jobs <= 1 or len(tasks) <= 1:
        return [_run_one(t) for t in tasks]
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks))) as pool:
        return list(pool.map(_run_one, tasks))


def seeds(scenario: Scenario, runs: int, seed: int | None) -> list[int]:
    """``runs`` consecutive seeds from ``seed`` (default: the scenario's own)."""
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs}")
    first = scenario.seed if seed is None else seed
    return [first + i for i in range(runs)]


# --- Cramer-Rao bound at the true poses ----------------------------------------------------------


class _Bounds:
    """Robot-only planar CRLB of a scenario's agents, cached per true pose."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        roles = {r.role: r for r in scenario.robots}
        world = np.array([roles[name].position for name in BEACON_ROLE_NAMES], dtype=float)
        # FixRecord.truth is in the beacons' global frame: express the beacons in it too.
        self.beacons = beacon_frame(*world).to_global(world)
        self.model = signal_model(scenario.radio)
        self.packets = scenario.agent.packets_per_source
        self._cached = lru_cache(maxsize=None)(self._compute)

    def _compute(self, robot: str, pose: tuple[float, float, float, float]) -> float:
        layout = self.scenario.layout_of(self.scenario.robot(robot))
        bound = crlb(self.beacons, np.array(pose), layout, self.model, self.packets, setting="robot-only", planar=True)
        return bound.position_rms_m

    def __call__(self, record: FixRecord) -> float:
        pose = tuple(round(v, 9) for v in (*record.truth, record.truth_heading_rad))
        return self._cached(record.robot, pose)


# --- summaries --------------------------------------------------------------------------------


def _rms(values: Iterable[float]) -> float | None:
    values = list(values)
    return float(math.sqrt(np.mean(np.square(values)))) if values else None


def summarize(records: Sequence[FixRecord], bounds: _Bounds) -> dict:
    """Fixes, failed fixes, mean error, RMSE, standard error of the mean, median and maximum
    error, horizontal (xy) mean error and RMSE, and CRLB (RMS) of ``records``. Failed fixes (no position) count in
    ``failed`` and in no error figure.

    ``*_error_m`` / ``rmse_m`` are 3-D, the paper's metric: its method takes each beacon's z
    from a clamped square root, so the beacon frame tilts and the fix leaves the plane. The
    planar CRLB bounds the horizontal error only: compare it with ``rmse_xy_m``."""
    ok = [r for r in records if r.error_m is not None]
    errors = [r.error_m for r in ok]
    horizontal = [math.hypot(r.estimate[0] - r.truth[0], r.estimate[1] - r.truth[1]) for r in ok]
    n = len(errors)
    return {
        "fixes": len(records),
        "failed": len(records) - n,
        "mean_error_m": float(np.mean(errors)) if n else None,
        "rmse_m": _rms(errors),
        "sem_m": float(np.std(errors, ddof=1) / math.sqrt(n)) if n > 1 else None,
        "median_error_m": float(np.median(errors)) if n else None,
        "max_error_m": float(np.max(errors)) if n else None,
        "mean_error_xy_m": float(np.mean(horizontal)) if n else None,
        "rmse_xy_m": _rms(horizontal),
        "crlb_m": _rms(bounds(r) for r in records),
    }


# --- the three experiments ------------------------------------------------------------------------


def noise_rows(
    runs: int = DEFAULT_RUNS, seed: int | None = None, sigmas: Sequence[float] = SIGMAS, jobs: int = 1
) -> list[dict]:
    """The noise sweep: one row per noise level ``sigma`` (fraction, 0.1 = 10 %).

    Every level uses the same seeds (the paper held its random seed fixed across levels).
    """
    base = load_scenario(NOISE_SCENARIO)
    run_seeds = seeds(base, runs, seed)
    tasks = [(NOISE_SCENARIO, (f"radio.sigma={s!r}", f"seed={k}")) for s in sigmas for k in run_seeds]
    results = run_many(tasks, jobs)
    rows = []
    for i, sigma in enumerate(sigmas):
        records = [r for fixes in results[i * runs : (i + 1) * runs] for r in fixes]
        bounds = _Bounds(load_scenario(NOISE_SCENARIO, overrides=[f"radio.sigma={sigma!r}"]))
        rows.append({"sigma": float(sigma), "runs": runs, **summarize(records, bounds), "paper_m": PAPER_NOISE_M.get(round(sigma, 6))})
    return rows


def _distance_note(distance: float, first: bool) -> str:
    if first:
        return "~0.1 m (close)"
    if 3.0 <= distance <= 3.5:
        return "best (3-3.5 m)"
    if distance <= 6.0:
        return "< 1 m"
    return ""


def distance_rows(runs: int = DEFAULT_RUNS, seed: int | None = None, jobs: int = 1) -> list[dict]:
    """The distance experiment: one row per stop of the line walk (``fixes_per_stop`` fixes
    each), with the true distance to beacon A (equal to that to B on the bisector)."""
    base = load_scenario(DISTANCE_SCENARIO)
    per_stop = base.agent.motion.fixes_per_stop
    results = run_many([(DISTANCE_SCENARIO, (f"seed={k}",)) for k in seeds(base, runs, seed)], jobs)
    stops: dict[int, list[FixRecord]] = {}
    for fixes in results:
        for record in fixes:
            stops.setdefault(record.index // per_stop, []).append(record)
    bounds = _Bounds(base)
    rows = []
    for stop in sorted(stops):
        records = stops[stop]
        # Global frame: A is the origin, so the distance to A is the norm of the truth.
        distance = float(np.mean([np.linalg.norm(r.truth) for r in records]))
        rows.append(
            {
                "stop": stop,
                "distance_m": distance,
                "runs": runs,
                **summarize(records, bounds),
                "paper_m": PAPER_DISTANCE_CLOSE_M if stop == 0 else None,
                "paper_note": _distance_note(distance, stop == 0),
            }
        )
    return rows


def swarm_rows(runs: int = DEFAULT_RUNS, seed: int | None = None, jobs: int = 1) -> list[dict]:
    """The swarm experiment: one row per agent, with chatter (the paper's setting, in
    ``mean_error_m`` etc.) and without (``*_no_chatter``), same seeds for both."""
    base = load_scenario(SWARM_SCENARIO)
    run_seeds = seeds(base, runs, seed)
    tasks = [(SWARM_SCENARIO, (f"seed={k}",)) for k in run_seeds]
    tasks += [(SWARM_SCENARIO, (f"seed={k}", "chatter.enabled=false")) for k in run_seeds]
    results = run_many(tasks, jobs)
    with_chatter = [r for fixes in results[:runs] for r in fixes]
    without = [r for fixes in results[runs:] for r in fixes]
    bounds = _Bounds(base)
    world = {r.id: r for r in base.robots}
    beacon_ids = [next(r.id for r in base.robots if r.role == name) for name in BEACON_ROLE_NAMES]
    rows = []
    for robot in [r.id for r in base.robots if r.role == "agent"]:
        on = summarize([r for r in with_chatter if r.robot == robot], bounds)
        off = summarize([r for r in without if r.robot == robot], bounds)
        position = np.array(world[robot].position)
        rows.append(
            {
                "robot": robot,
                "runs": runs,
                "distance_to_beacons_m": [float(np.linalg.norm(position - world[b].position)) for b in beacon_ids],
                **on,
                **{f"{key}_no_chatter": value for key, value in off.items() if key != "crlb_m"},
            }
        )
    return rows


# --- output -------------------------------------------------------------------------------------


def _m(value: float | None, width: int = 8) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:>{width}.3f}"


def format_report(noise: list[dict], distance: list[dict], swarm: list[dict]) -> str:
    """The three tables as text."""
    out = ["Noise sweep (paper-noise: 1 robot, 10 fixes per run, random moves)"]
    out.append(
        f"{'noise':>6} {'fixes':>6} {'failed':>6} {'mean m':>8} {'median m':>8} {'rmse m':>8} {'xy rmse':>8} "
        f"{'CRLB m':>8} {'paper m':>8}"
    )
    for row in noise:
        paper = "-" if row["paper_m"] is None else f"~{row['paper_m']:.1f}"
        out.append(
            f"{row['sigma'] * 100:>5.0f}% {row['fixes']:>6} {row['failed']:>6} {_m(row['mean_error_m'])} "
            f"{_m(row['median_error_m'])} "
            f"{_m(row['rmse_m'])} {_m(row['rmse_xy_m'])} {_m(row['crlb_m'])} {paper:>8}"
        )
    out.append("")
    out.append("Distance (paper-distance: 10 % noise, 10 fixes per stop, on the bisector of AB)")
    out.append(f"{'dist m':>6} {'fixes':>6} {'failed':>6} {'mean m':>8} {'rmse m':>8} {'xy rmse':>8} {'CRLB m':>8}  paper")
    for row in distance:
        out.append(
            f"{row['distance_m']:>6.2f} {row['fixes']:>6} {row['failed']:>6} {_m(row['mean_error_m'])} "
            f"{_m(row['rmse_m'])} {_m(row['rmse_xy_m'])} {_m(row['crlb_m'])}  {row['paper_note']}"
        )
    out.append("")
    out.append("Swarm (paper-swarm: 3 static robots, 10 fixes each per run, 10 % noise)")
    out.append(
        f"{'robot':<11} {'d A/B/C m':<13} {'fixes':>5} {'mean m':>8} {'rmse m':>8} {'xy rmse':>8} "
        f"{'| mean m':>8} {'rmse m':>8} {'xy rmse':>8} {'| CRLB m':>8}"
    )
    for row in swarm:
        dist = "/".join(f"{d:.1f}" for d in row["distance_to_beacons_m"])
        out.append(
            f"{row['robot']:<11} {dist:<13} {row['fixes']:>5} {_m(row['mean_error_m'])} {_m(row['rmse_m'])} "
            f"{_m(row['rmse_xy_m'])} {_m(row['mean_error_m_no_chatter'])} {_m(row['rmse_m_no_chatter'])} "
            f"{_m(row['rmse_xy_m_no_chatter'])} {_m(row['crlb_m'])}"
        )
    out.append("  (left: chatter on, the paper's setting; right of '|': chatter.enabled=false, same seeds;")
    out.append("   fixes counted per setting)")
    out.append("  paper: cross-talk barely hurt; the distance to the beacons matters")
    return "\n".join(out)


#: File names of the figures ``--plots DIR`` writes, and their size (inches at ``PLOT_DPI``).
NOISE_PLOT, DISTANCE_PLOT = "noise.png", "distance.png"
PLOT_SIZE_IN, PLOT_DPI = (7.0, 4.5), 100
#: What the paper's text says of the distance experiment, drawn beside ours: below 1 m up to
#: 6 m, best between 3 and 3.5 m.
PAPER_DISTANCE_BELOW_1M_UP_TO_M = 6.0
PAPER_DISTANCE_BEST_M = (3.0, 3.5)


def _figure():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=PLOT_SIZE_IN, dpi=PLOT_DPI)
    FigureCanvasAgg(fig)
    return fig, fig.subplots()


def _errorbars(rows: Sequence[dict]) -> list[float]:
    return [0.0 if row["sem_m"] is None else row["sem_m"] for row in rows]


def plot_noise(rows: Sequence[dict], path: str | os.PathLike) -> None:
    """The noise figure: our mean error (with its standard error) and the CRLB per noise level,
    and the paper's figures (:data:`PAPER_NOISE_M`) marked beside them."""
    fig, ax = _figure()
    ok = [row for row in rows if row["mean_error_m"] is not None]
    percent = [row["sigma"] * 100 for row in ok]
    ax.errorbar(percent, [row["mean_error_m"] for row in ok], yerr=_errorbars(ok), fmt="o-", capsize=3,
                label=f"ours: mean error ({ok[0]['runs'] if ok else 0} run(s) per level)")
    bounded = [row for row in ok if row["crlb_m"] is not None]
    ax.plot([row["sigma"] * 100 for row in bounded], [row["crlb_m"] for row in bounded], "s--", ms=4,
            color="grey", label="CRLB (planar, RMS)")
    paper = [row for row in rows if row["paper_m"] is not None]
    ax.plot([row["sigma"] * 100 + 1.0 for row in paper], [row["paper_m"] for row in paper], "D", ms=8,
            color="C3", label="paper (reported)")
    for row in paper:
        ax.annotate(f"~{row['paper_m']:.1f}", (row["sigma"] * 100 + 1.0, row["paper_m"]),
                    textcoords="offset points", xytext=(6, -4), color="C3")
    ax.set(title="Noise sweep (paper-noise)", xlabel="noise sigma (%)", ylabel="position error (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(os.fspath(path), dpi=PLOT_DPI, format="png")


def plot_distance(rows: Sequence[dict], path: str | os.PathLike) -> None:
    """The distance figure: our mean error (with its standard error) and the CRLB per stop of the
    walk, and what the paper reports (~0.1 m close, below 1 m up to 6 m, best at 3-3.5 m)."""
    fig, ax = _figure()
    ok = [row for row in rows if row["mean_error_m"] is not None]
    distance = [row["distance_m"] for row in ok]
    ax.errorbar(distance, [row["mean_error_m"] for row in ok], yerr=_errorbars(ok), fmt="o-", capsize=3,
                label=f"ours: mean error ({ok[0]['runs'] if ok else 0} run(s))")
    bounded = [row for row in ok if row["crlb_m"] is not None]
    ax.plot([row["distance_m"] for row in bounded], [row["crlb_m"] for row in bounded], "s--", ms=4,
            color="grey", label="CRLB (planar, RMS)")
    paper = [row for row in rows if row["paper_m"] is not None]
    ax.plot([row["distance_m"] for row in paper], [row["paper_m"] for row in paper], "D", ms=8, color="C3",
            label="paper (reported)")
    for row in paper:
        ax.annotate(f"~{row['paper_m']:.1f} m", (row["distance_m"], row["paper_m"]), textcoords="offset points",
                    xytext=(8, 4), color="C3")
    if rows:
        start = min(row["distance_m"] for row in rows)
        ax.hlines(1.0, start, PAPER_DISTANCE_BELOW_1M_UP_TO_M, colors="C3", linestyles=":",
                  label=f"paper: < 1 m up to {PAPER_DISTANCE_BELOW_1M_UP_TO_M:.0f} m")
    ax.axvspan(*PAPER_DISTANCE_BEST_M, color="C3", alpha=0.12,
               label=f"paper: best at {PAPER_DISTANCE_BEST_M[0]:g}-{PAPER_DISTANCE_BEST_M[1]:g} m")
    ax.set(title="Distance (paper-distance, 10 % noise)", xlabel="distance to beacons A and B (m)",
           ylabel="position error (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(os.fspath(path), dpi=PLOT_DPI, format="png")


def write_plots(noise: Sequence[dict], distance: Sequence[dict], directory: str | os.PathLike) -> list[str]:
    """Write :data:`NOISE_PLOT` and :data:`DISTANCE_PLOT` into ``directory``; their paths."""
    os.makedirs(directory, exist_ok=True)
    paths = [os.path.join(directory, NOISE_PLOT), os.path.join(directory, DISTANCE_PLOT)]
    plot_noise(noise, paths[0])
    plot_distance(distance, paths[1])
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--runs", type=int, default=DEFAULT_RUNS, help=f"runs per experiment (seeds seed, seed+1, ...); default {DEFAULT_RUNS}"
    )
    parser.add_argument("--seed", type=int, default=None, help="first seed (default: each scenario's own)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: CPU count)")
    parser.add_argument("--json", metavar="PATH", type=output_path, help="also write the rows as JSON to PATH")
    parser.add_argument("--plots", metavar="DIR", help=f"also write {NOISE_PLOT} and {DISTANCE_PLOT} (matplotlib) into DIR")
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be >= 1")
    if args.plots:
        try:
            os.makedirs(args.plots, exist_ok=True)  # written last: a directory it cannot make fails now
        except OSError as exc:
            parser.error(f"--plots {args.plots}: {exc.strerror}")
    if args.plots:
        try:
            import matplotlib  # noqa: F401  (fail before the simulation, not after)
        except ImportError:
            parser.error("--plots needs matplotlib: pip install 'rssi-swarm[report]'")

    start = time.perf_counter()
    noise = noise_rows(args.runs, args.seed, jobs=args.jobs)
    distance = distance_rows(args.runs, args.seed, jobs=args.jobs)
    swarm = swarm_rows(args.runs, args.seed, jobs=args.jobs)
    elapsed = time.perf_counter() - start

    print(f"Reproducing Lentzas & Vrakas (AREA 2023): {args.runs} run(s) per experiment, figures pooled over the fixes")
    print("mean/rmse: 3-D position error (the paper's metric); xy rmse: horizontal only")
    print("CRLB: robot-only, planar, at the true positions, RMS over the fixes (a floor for the xy RMSE)\n")
    print(format_report(noise, distance, swarm))
    print(f"\n{elapsed:.1f} s of simulation")
    if args.json:
        document = {"runs": args.runs, "seed": args.seed, "noise": noise, "distance": distance, "swarm": swarm}
        with open(args.json, "w") as fh:
            json.dump(document, fh, indent=2)
            fh.write("\n")
    if args.plots:
        for path in write_plots(noise, distance, args.plots):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
