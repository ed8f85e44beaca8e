"""Monte-Carlo accuracy of the localizers against the Cramer-Rao bound of their setting.

The paper's protocol (DESIGN.md sections 2 and 3): beacons A (0, 0, 0), B (4, 0, 0),
C (2, 3.464, 0) (equilateral triangle, 4 m side; this is already the beacons' global frame),
the enhanced receiver layout of radius r = 0.2 m, K = 100 packets per beacon and receiver.
Every trial draws a robot pose uniformly in the demo arena ``x in [-1, 5], y in [-1.5, 4.5]``
(z = 0), at least ``MARGIN_M`` = 0.5 m from every beacon (nearer, a beacon is inside the
robot's receiver ring's near field and nobody parks there), with a heading uniform in
``[-pi, pi)``. The same poses and the same standard normal draws are used at every noise level
and for every method (common random numbers: the rows differ only by what they vary).

Readings: for the Webots model a packet reads ``S (1 + sigma n)``, so the mean of K packets is
exactly ``N(S, sigma^2 S^2 / K)``; for the log-distance model (``p0_dbm`` = -40, exponent 2,
``d0`` = 1 m) the mean of K dBm readings is exactly ``N(mu, sigma_dB^2 / K)``. The mean is
drawn directly from that distribution by default (``--simulate-packets`` draws all K packets
and averages them instead; same distribution, different random numbers).

Methods and their bounds (planar: heights known, every estimator run with ``planar=True``):

- ``paper``: the closed form (robot-only information; it estimates z from a square root, so
  its fix leaves the plane; ``rmse_m`` is 3-D, ``rmse_xy_m`` horizontal);
- ``ml``: maximum likelihood, robot-only (:mod:`swarm.estimators.ml`);
- ``surveyed``: maximum likelihood with the beacons' true global coordinates
  (``BeaconObservation.coordinates``), known-beacon information.

``crlb_m`` is the planar position bound of the method's setting at each trial's true pose,
combined over the trials as an RMS (``sqrt(mean(trace))``), the floor for the RMSE of an
unbiased estimator; ``ratio = rmse_m / crlb_m``.

    python tools/bench_accuracy.py [--trials N] [--seed S] [--jobs J] [--json PATH]

The row functions (:func:`accuracy_rows`, :func:`summarize`, :func:`run_chunk`) are pure
apart from the computing and importable; :func:`main` is the only place that parses arguments
or prints.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from swarm.crlb import crlb
from swarm.estimators import BeaconObservation, Measurement, get_estimator
from swarm.geometry import beacon_frame, enhanced_layout, receiver_positions
from swarm.radio import LogDistanceModel, WebotsModel

#: Beacons A, B, C (metres); A at the origin, B on +x, C on the +y side: the global frame.
TRIANGLE = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [2.0, 3.464, 0.0]])
RADIUS_M = 0.2
PACKETS = 100
WEBOTS_SIGMAS = (0.1, 0.2, 0.3, 0.4, 0.5)
LOG_SIGMAS_DB = (2.0, 4.0, 6.0)
P0_DBM, EXPONENT = -40.0, 2.0
#: Pose region (x_min, y_min, x_max, y_max), metres: the demo arena.
REGION = (-1.0, -1.5, 5.0, 4.5)
#: Smallest distance from the robot centre to any beacon, metres.
MARGIN_M = 0.5
METHODS = ("paper", "ml", "surveyed")
SETTING = {"paper": "robot-only", "ml": "robot-only", "surveyed": "known-beacons"}
#: Trials per noise level by default: ~70 s on 2 idle cores (~140 s of CPU). The bootstrap
#: standard error of ml's RMSE / CRLB is ~0.07-0.13 at this size (heavy-tailed errors).
DEFAULT_TRIALS = 1500
#: Trials per work unit; the random streams are keyed by (seed, chunk), so results do not
#: depend on the number of processes.
CHUNK = 100

# --- the Monte-Carlo ---------------------------------------------------------------------------


def make_model(kind: str, noise: float):
    """``("webots", sigma)`` or ``("log-distance", sigma_dB)`` -> the radio model."""
    if kind == "webots":
        return WebotsModel(sigma=noise)
    if kind == "log-distance":
        return LogDistanceModel(p0_dbm=P0_DBM, exponent=EXPONENT, sigma_db=noise)
    raise ValueError(f"unknown model {kind!r}")


def sample_poses(rng: np.random.Generator, n: int, region=REGION, margin: float = MARGIN_M) -> np.ndarray:
    """``n`` poses (x, y, 0, heading) uniform in ``region`` and >= ``margin`` from every beacon."""
    x0, y0, x1, y1 = region
    out = np.empty((0, 4))
    while len(out) < n:
        k = 2 * (n - len(out)) + 8
        xy = np.column_stack([rng.uniform(x0, x1, k), rng.uniform(y0, y1, k)])
        keep = np.min(np.linalg.norm(xy[:, None, :] - TRIANGLE[None, :, :2], axis=-1), axis=1) >= margin
        xy = xy[keep]
        poses = np.column_stack([xy, np.zeros(len(xy)), rng.uniform(-np.pi, np.pi, len(xy))])
        out = np.concatenate([out, poses])
    return out[:n]


def true_distances(poses: np.ndarray, layout) -> np.ndarray:
    """Receiver-beacon distances (n, m, 3), metres."""
    q = receiver_positions(poses, layout)
    return np.linalg.norm(q[:, :, None, :] - TRIANGLE[None, None, :, :], axis=-1)


def mean_readings(model, distances: np.ndarray, normals: np.ndarray, packets: int = PACKETS) -> np.ndarray:
    """Mean of ``packets`` readings per receiver and beacon, drawn from its exact distribution.

    Webots: ``S (1 + sigma / sqrt(K) n)``, ``S = P / d^2``; log-distance:
    ``mu(d) + sigma_dB / sqrt(K) n`` in dBm. ``normals`` (same shape as ``distances``) are the
    standard normal draws ``n``.
    """
    if isinstance(model, WebotsModel):
        return model.mean_power(distances) * (1.0 + model.sigma / math.sqrt(packets) * normals)
    mu = model.p0_dbm - 10.0 * model.exponent * np.log10(distances / model.d0_m)
    return mu + model.sigma_db / math.sqrt(packets) * normals


def simulated_mean_readings(model, distances: np.ndarray, packet_normals: np.ndarray) -> np.ndarray:
    """The same by simulating every packet: ``packet_normals`` has a trailing axis of K."""
    packets = model.measure(model.mean_power(distances)[..., None], packet_normals)  # linear or dBm
    return packets.mean(axis=-1)


def _chunk_rng(seed: int, chunk: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, chunk]))


def run_chunk(task: tuple) -> dict:
    """One work unit: ``(kind, noise, seed, chunk, trials, methods, simulate_packets)``.

    Returns per-trial arrays: for each method ``err3`` (3-D position error, m), ``errxy``
    (horizontal, m), ``errh`` (|heading error|, rad; NaN when failed) and ``failed``; for each
    setting the planar CRLB ``crlb/<setting>`` (position rms, m) and ``crlbh/<setting>``
    (heading rms, rad) at the true pose.
    """
    kind, noise, seed, chunk, trials, methods, simulate_packets = task
    rng = _chunk_rng(seed, chunk)
    layout = enhanced_layout(RADIUS_M)
    model = make_model(kind, noise)
    poses = sample_poses(rng, trials)
    distances = true_distances(poses, layout)
    if simulate_packets:
        readings = simulated_mean_readings(model, distances, rng.standard_normal(distances.shape + (PACKETS,)))
    else:
        readings = mean_readings(model, distances, rng.standard_normal(distances.shape))
    frame = beacon_frame(*TRIANGLE)
    truth = frame.to_global(poses[:, :3])
    truth_heading = frame.heading_to_global(poses[:, 3])
    counts = np.full(layout.size, PACKETS)
    out: dict[str, np.ndarray] = {}
    for method in methods:
        estimator = get_estimator(method)
        err3, errxy, errh = (np.full(trials, np.nan) for _ in range(3))
        for t in range(trials):
            observations = {
                role: BeaconObservation(mean=readings[t, :, j], count=counts, coordinates=TRIANGLE[j])
                for j, role in enumerate("ABC")
            }
            fix = estimator(Measurement(layout=layout, model=model, observations=observations), planar=True)
            if fix.ok:
                delta = fix.position - truth[t]
                err3[t] = np.linalg.norm(delta)
                errxy[t] = np.hypot(delta[0], delta[1])
                errh[t] = abs((fix.heading - truth_heading[t] + np.pi) % (2 * np.pi) - np.pi)
        out[f"err3/{method}"], out[f"errxy/{method}"], out[f"errh/{method}"] = err3, errxy, errh
    for setting in sorted({SETTING[m] for m in methods}):
        bounds = [crlb(TRIANGLE, pose, layout, model, PACKETS, setting=setting, planar=True) for pose in poses]
        out[f"crlb/{setting}"] = np.array([b.position_rms_m for b in bounds])
        out[f"crlbh/{setting}"] = np.array([b.heading_rms_rad for b in bounds])
    return out


def _rms(values: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else None


def summarize(method: str, kind: str, noise: float, data: dict) -> dict:
    """One row from the pooled per-trial arrays of :func:`run_chunk` (failed fixes count in
    ``failed`` and in no error figure; the bound is over all trials)."""
    err3, errxy, errh = data[f"err3/{method}"], data[f"errxy/{method}"], data[f"errh/{method}"]
    ok = np.isfinite(err3)
    n = int(np.sum(ok))
    setting = SETTING[method]
    bound = _rms(data[f"crlb/{setting}"])
    rmse = _rms(err3[ok])
    rmse_xy = _rms(errxy[ok])
    return {
        "method": method,
        "model": kind,
        "sigma": float(noise),
        "unit": "relative" if kind == "webots" else "dB",
        "setting": setting,
        "trials": int(len(err3)),
        "failed": int(len(err3) - n),
        "mean_error_m": float(np.mean(err3[ok])) if n else None,
        "sem_m": float(np.std(err3[ok], ddof=1) / math.sqrt(n)) if n > 1 else None,
        "rmse_m": rmse,
        "rmse_xy_m": rmse_xy,
        "crlb_m": bound,
        "ratio": rmse / bound if rmse is not None and bound else None,
        "ratio_xy": rmse_xy / bound if rmse_xy is not None and bound else None,
        "heading_rmse_rad": _rms(errh[ok]),
        "crlb_heading_rad": _rms(data[f"crlbh/{setting}"]),
    }


def _levels(webots_sigmas: Sequence[float], log_sigmas_db: Sequence[float]) -> list[tuple[str, float]]:
    return [("webots", float(s)) for s in webots_sigmas] + [("log-distance", float(s)) for s in log_sigmas_db]


def accuracy_rows(
    trials: int = DEFAULT_TRIALS,
    seed: int = 0,
    jobs: int = 1,
    webots_sigmas: Sequence[float] = WEBOTS_SIGMAS,
    log_sigmas_db: Sequence[float] = LOG_SIGMAS_DB,
    methods: Sequence[str] = METHODS,
    simulate_packets: bool = False,
) -> list[dict]:
    """Rows (method x noise level) of the Monte-Carlo, in level order then method order.

    ``trials`` poses per level, the same poses and normal draws at every level; deterministic
    in ``seed`` and independent of ``jobs``.
    """
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    methods = tuple(methods)
    unknown = set(methods) - set(SETTING)
    if unknown:
        raise ValueError(f"unknown methods {sorted(unknown)}; known: {list(SETTING)}")
    levels = _levels(webots_sigmas, log_sigmas_db)
    sizes = [min(CHUNK, trials - start) for start in range(0, trials, CHUNK)]
    tasks = [(kind, noise, seed, c, size, methods, simulate_packets) for kind, noise in levels for c, size in enumerate(sizes)]
    if jobs <= 1 or len(tasks) <= 1:
        results = [run_chunk(t) for t in tasks]
    else:
        with ProcessPoolExecutor(max_workers=min(jobs, len(tasks))) as pool:
            results = list(pool.map(run_chunk, tasks, chunksize=1))
    rows = []
    per_level = len(sizes)
    for i, (kind, noise) in enumerate(levels):
        parts = results[i * per_level : (i + 1) * per_level]
        data = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        rows += [summarize(method, kind, noise, data) for method in methods]
    return rows


# --- targets -----------------------------------------------------------------------------------


def _row(rows: list[dict], method: str, kind: str, noise: float) -> dict | None:
    return next((r for r in rows if r["method"] == method and r["model"] == kind and abs(r["sigma"] - noise) < 1e-12), None)


def targets(rows: list[dict]) -> list[dict]:
    """The issue's accuracy targets, each with the measured value and whether it is met.

    ml: RMSE <= 1.25 x robot-only CRLB at sigma 0.1..0.3 and mean error >= 3x lower than the
    paper's; surveyed: RMSE <= 1.10 x known-beacon CRLB at sigma 0.1..0.5, and mean error
    >= 20x lower than the paper's at sigma 0.1 (Webots model).
    """
    out = []

    def add(name: str, value: float | None, limit: float, upper: bool) -> None:
        met = value is not None and (value <= limit if upper else value >= limit)
        out.append({"target": name, "value": value, "limit": limit, "met": bool(met)})

    for sigma in (0.1, 0.2, 0.3):
        ml, paper = _row(rows, "ml", "webots", sigma), _row(rows, "paper", "webots", sigma)
        if ml:
            add(f"ml RMSE/CRLB at sigma {sigma} <= 1.25", ml["ratio"], 1.25, True)
        if ml and paper and ml["mean_error_m"]:
            add(f"paper/ml mean error at sigma {sigma} >= 3", paper["mean_error_m"] / ml["mean_error_m"], 3.0, False)
    for sigma in WEBOTS_SIGMAS:
        surveyed = _row(rows, "surveyed", "webots", sigma)
        if surveyed:
            add(f"surveyed RMSE/CRLB at sigma {sigma} <= 1.10", surveyed["ratio"], 1.10, True)
    surveyed, paper = _row(rows, "surveyed", "webots", 0.1), _row(rows, "paper", "webots", 0.1)
    if surveyed and paper and surveyed["mean_error_m"]:
        add("paper/surveyed mean error at sigma 0.1 >= 20", paper["mean_error_m"] / surveyed["mean_error_m"], 20.0, False)
    return out


# --- output -------------------------------------------------------------------------------------


def _f(value: float | None, width: int = 8, digits: int = 3) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:>{width}.{digits}f}"


def format_table(rows: list[dict]) -> str:
    """The rows as a text table."""
    head = (
        f"{'model':<12} {'noise':>6} {'method':<9} {'fail':>4} {'mean m':>8} {'rmse m':>8} {'xy rmse':>8} "
        f"{'CRLB m':>8} {'ratio':>6} {'hdg rms':>8} {'hdg CRLB':>8}  setting"
    )
    out = [head]
    previous = None
    for row in rows:
        level = (row["model"], row["sigma"])
        if previous is not None and level != previous:
            out.append("")
        previous = level
        noise = f"{row['sigma'] * 100:.0f}%" if row["model"] == "webots" else f"{row['sigma']:g}dB"
        out.append(
            f"{row['model']:<12} {noise:>6} {row['method']:<9} {row['failed']:>4} {_f(row['mean_error_m'])} "
            f"{_f(row['rmse_m'])} {_f(row['rmse_xy_m'])} {_f(row['crlb_m'])} {_f(row['ratio'], 6, 2)} "
            f"{_f(row['heading_rmse_rad'])} {_f(row['crlb_heading_rad'])}  {row['setting']}"
        )
    return "\n".join(out)


def format_targets(checks: list[dict]) -> str:
    return "\n".join(
        f"  [{'met' if c['met'] else 'MISSED'}] {c['target']}: {_f(c['value'], 0, 2).strip()}" for c in checks
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=DEFAULT_TRIALS, help=f"poses per noise level (default {DEFAULT_TRIALS})")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: CPU count)")
    parser.add_argument("--simulate-packets", action="store_true", help="average K simulated packets instead of drawing the mean")
    parser.add_argument("--json", metavar="PATH", help="also write the rows as JSON to PATH")
    args = parser.parse_args(argv)
    if args.trials < 1:
        parser.error("--trials must be >= 1")

    start = time.perf_counter()
    rows = accuracy_rows(args.trials, args.seed, args.jobs, simulate_packets=args.simulate_packets)
    elapsed = time.perf_counter() - start
    checks = targets(rows)

    x0, y0, x1, y1 = REGION
    print(
        f"Accuracy vs Cramer-Rao bound: 4 m triangle, enhanced layout r = {RADIUS_M} m, K = {PACKETS}, "
        f"{args.trials} trials per noise level (seed {args.seed})"
    )
    print(
        f"poses uniform in x [{x0:g}, {x1:g}] x y [{y0:g}, {y1:g}] m, >= {MARGIN_M} m from every beacon, "
        "random heading; same poses and draws at every level"
    )
    print(
        "readings: " + ("K packets simulated and averaged" if args.simulate_packets else "mean of K packets drawn from its exact distribution")
        + f"; log-distance: p0 {P0_DBM:g} dBm, exponent {EXPONENT:g}"
    )
    print("mean/rmse: 3-D position error; CRLB: planar bound of the method's setting, RMS over the trials; ratio = rmse / CRLB\n")
    print(format_table(rows))
    print("\nTargets:")
    print(format_targets(checks))
    print(f"\n{elapsed:.1f} s wall, {args.jobs} process(es)")
    if args.json:
        document = {
            "trials": args.trials,
            "seed": args.seed,
            "region": list(REGION),
            "margin_m": MARGIN_M,
            "packets": PACKETS,
            "simulate_packets": args.simulate_packets,
            "rows": rows,
            "targets": checks,
            "wall_s": elapsed,
        }
        with open(args.json, "w") as fh:
            json.dump(document, fh, indent=2)
            fh.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
