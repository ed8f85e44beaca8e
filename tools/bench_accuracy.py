"""Monte-Carlo accuracy of the localizers against the Cramer-Rao bound of their setting.

The paper's protocol, as the batch simulator runs it: beacons A (0, 0, 0), B (4, 0, 0),
C (2, 3.464, 0) (equilateral triangle, 4 m side; this is already the beacons' global frame),
the enhanced receiver layout of radius r = 0.2 m, K = 100 packets per beacon and receiver.
Every trial draws a robot pose (z = 0) uniformly in a region, at least ``MARGIN_M`` = 0.5 m
from every beacon (nearer, a beacon is inside the robot's receiver ring's near field and nobody
parks there), with a heading uniform in ``[-pi, pi)``. Two regions (:data:`REGIONS`):

- ``triangle``: inside the beacons' triangle, the issue's protocol, where its targets are
  checked: its reference figures put the robot among the beacons (see "The issue's reference
  figures" below);
- ``arena``: the demo arena ``x in [-1, 5], y in [-1.5, 4.5]``, which adds poses up to ~3 m
  outside the triangle, where the robot-only problem turns nonlinear (see "Reading the ml rows").

Within a region the same poses and the same standard normal draws are used at every noise
level and for every method (common random numbers: the rows differ only by what they vary).

Readings: for the Webots model a packet reads ``S (1 + sigma n)``, so the mean of K packets is
exactly ``N(S, sigma^2 S^2 / K)``; for the log-distance model (``p0_dbm`` = -40, exponent 2,
``d0`` = 1 m) the mean of K dBm readings is exactly ``N(mu, sigma_dB^2 / K)``. The mean is
drawn directly from that distribution by default (``--simulate-packets`` draws all K packets
and averages them instead; same distribution, different random numbers).

Methods and their bounds (planar: heights known, every estimator run with ``planar=True``):

- ``paper``: the closed form (robot-only information; it estimates z from a square root, so
  its fix leaves the plane; ``rmse_m`` is 3-D, ``rmse_xy_m`` horizontal);
- ``ml``: maximum likelihood, robot-only (:mod:`swarm.core.estimators.ml`);
- ``surveyed``: maximum likelihood with the beacons' true global coordinates
  (``BeaconObservation.coordinates``), known-beacon information.

``crlb_m`` is the planar position bound of the method's setting at each trial's true pose,
combined over the trials as an RMS (``sqrt(mean(trace))``), the floor for the RMSE of an
unbiased estimator; ``ratio = rmse_m / crlb_m``.

Reading the ``ml`` rows (issue #4)
----------------------------------
Inside the triangle ``ml`` is efficient: RMSE 1.01 / 1.02 / 1.03 x CRLB at sigma 0.1 / 0.2 /
0.3 (seed 0; seeds 1-3: 0.98-1.04), mean error 5.6 / 4.1 / 3.5 x lower than the paper
method's. Over the arena it is not, at higher noise: 1.13 / 1.40 / 1.45 x, because of the
far poses. There ``ml``'s errors are heavy-tailed: at sigma 0.2 (seed 0) the worst fixes are
7-22 x their own bound, the median 0.7 x. They are genuine maximum-likelihood fixes, not search
failures or an artefact of the first-order likelihood: in 4500 beacon fits per level, 108 further starts per
beacon find no lower minimum; the likelihood-ratio statistic of the six beacon coordinates,
``2 (L(truth) - L(fit))``, follows chi2(6) (mean 6.0-6.1, 0.8-0.9 % of fixes above its 99 %
quantile at sigma 0.1-0.3; 9.3 for the 12 x fix of the unit tests); maximizing the exact likelihood of the mean
readings instead changes the RMSE by 0.1 % (paired, 12,000 fixes at sigma 0.3). The tails come
from the frame map (:mod:`swarm.core.estimators.ml`, "Accuracy"): far from A and B the fix is
strongly nonlinear in the angle they subtend, so the first-order CRLB is loose there. On the
arena's poses (seed 0), at sigma 0.1 / 0.2 / 0.3:

- the second-order Bhattacharyya bound ``G Sigma G^T + 1/2 tr(H Sigma H Sigma)`` for unbiased
  fixes (beacon estimates Gaussian in polar coordinates): 1.01 / 1.05 / 1.11 x CRLB;
- the frame map of exactly efficient Gaussian beacon estimates: RMSE 1.03 / 1.14 / 1.24 x CRLB,
  mean error 0.101 / 0.212 / 0.334 m (an efficient unbiased fix: 0.101 / 0.202 / 0.304 m);
- ``ml`` expected over 64 noise replicates on these poses: 1.04 / 1.18 / 1.27-1.29 x CRLB,
  mean error 0.102 / 0.216 / 0.344 m; one 1500-trial run scatters by sd 0.05 / 0.09 / 0.07.
  The default draw is an unlucky one at 0.2 (1.40; 2 of the 64 replicates are higher), and
  seeds 0-5 give 1.40, 1.02, 1.05, 1.06, 1.29, 1.21 there (1.45, 1.19, 1.16, 1.25, 1.34, 1.42
  at 0.3).

With the paper method's 0.412 / 0.689 / 0.969 m there (stable across seeds), "3 x lower mean error"
needs <= 0.230 m at 0.2 (``ml``: 0.216 expected) and <= 0.323 m at 0.3: within 6 % of an
efficient unbiased fix, closer than even the frame map of ideal beacon estimates gets (0.334 m);
``ml`` gives 0.344 m. Nor is 1.25 x CRLB at 0.3 within reach of the maximum-likelihood fix
(1.28 expected; 1.24 with ideal beacon estimates). A second-order bias correction
``g(s_hat) - 1/2 tr(H Sigma)`` was tried and rejected: 1.16 -> 1.17 at 0.2, 1.27 -> 1.72 at 0.3
(seeds 0-2).

The issue's reference figures
-----------------------------
The issue quotes, at sigma 0.1: paper method ~0.45 m mean error, robot-only CRLB ~0.14 m rms,
known-beacon CRLB ~0.02 m rms; this bench gives 0.32, 0.077 and 0.0077 m inside the triangle
(0.41, 0.175 and 0.0092 m over the arena). ``--references`` computes them under protocol
variants (1500 poses each, seed 0; region x what the noise perturbs):

    region    noise on  paper mean robot-only rms robot-only mean known rms known, C only
    issue                     0.45           0.14            0.14      0.02          0.02
    triangle  signal         0.316          0.077           0.071    0.0075        0.0172
    triangle  distance       0.471          0.154           0.141    0.0151        0.0344
    arena     signal         0.410          0.180           0.127    0.0091        0.0206
    arena     distance       0.689          0.360           0.255    0.0182        0.0412

(``robot-only rms`` is ``sqrt(mean(trace))``, the bench's ``crlb_m``; ``robot-only mean`` is
``mean(sqrt(trace))``; ``known, C only`` uses the centre receiver's ranges alone.) One
protocol matches all three figures to the precision quoted: poses inside the triangle with the
noise on the distance (``d (1 + sigma n)`` per packet: twice the Webots range error
``sigma d / 2``, so every bound doubles), 0.47, 0.14-0.15 and 0.015 m. So the issue's poses
are inside the triangle, which is why its targets are checked there; its noise is not the
project's radio model (the Webots receiver's ``S (1 + sigma n)``), so the bench keeps the Webots
noise, under which the triangle's bounds are half the issue's figures. Over the arena the far
poses dominate the robot-only RMS (0.180 m; 0.127 m averaged per fix, median 0.07 m), and the
centre receiver alone would give a known-beacon bound of 0.021 m, sqrt(5) x ours (the five
receivers see almost the same ranges: five times the information).

    python tools/bench_accuracy.py [--trials N] [--seed S] [--jobs J] [--regions R ...] [--json PATH]
    python tools/bench_accuracy.py --references [--trials N] [--seed S] [--json PATH]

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
from dataclasses import dataclass

import numpy as np

from swarm.core.crlb import crlb
from swarm.core.estimators import BeaconObservation, Measurement, get_estimator
from swarm.core.geometry import beacon_frame, enhanced_layout, receiver_positions
from swarm.runtime.process import output_path
from swarm.core.radio import LogDistanceModel, WebotsModel

#: Beacons A, B, C (metres); A at the origin, B on +x, C on the +y side: the global frame.
TRIANGLE = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [2.0, 3.464, 0.0]])
RADIUS_M = 0.2
PACKETS = 100
WEBOTS_SIGMAS = (0.1, 0.2, 0.3, 0.4, 0.5)
LOG_SIGMAS_DB = (2.0, 4.0, 6.0)
P0_DBM, EXPONENT = -40.0, 2.0
#: The demo arena (x_min, y_min, x_max, y_max), metres.
ARENA = (-1.0, -1.5, 5.0, 4.5)
#: Where the trials' poses are drawn: a box (x_min, y_min, x_max, y_max) in metres, and whether
#: only its part inside the beacons' triangle counts. ``triangle`` is the issue's protocol (its
#: reference figures put the robot among the beacons; module docstring) and carries its
#: targets; ``arena`` adds the far poses of the demo arena, outside the triangle.
REGIONS = {"triangle": ((0.0, 0.0, 4.0, 3.464), True), "arena": (ARENA, False)}
#: The region the issue's targets are checked in.
TARGET_REGION = "triangle"
#: Smallest distance from the robot centre to any beacon, metres.
MARGIN_M = 0.5
METHODS = ("paper", "ml", "surveyed")
SETTING = {"paper": "robot-only", "ml": "robot-only", "surveyed": "known-beacons"}
#: Trials per region and noise level by default: ~140 s on 2 cores for both regions. At this
#: size ml's RMSE / CRLB scatters across seeds by ~0.03 inside the triangle and by ~0.07-0.13
#: over the arena (heavy-tailed errors there).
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


def inside_triangle(xy: np.ndarray) -> np.ndarray:
    """Mask of the points (n, 2) inside (or on) the beacons' triangle."""
    a, b, c = TRIANGLE[:, :2]
    v0, v1, v2 = b - a, c - a, xy - a
    den = v0[0] * v1[1] - v0[1] * v1[0]
    u = (v2[:, 0] * v1[1] - v2[:, 1] * v1[0]) / den  # barycentric coordinates of b and c
    w = (v0[0] * v2[:, 1] - v0[1] * v2[:, 0]) / den
    return (u >= 0.0) & (w >= 0.0) & (u + w <= 1.0)


def sample_poses(
    rng: np.random.Generator, n: int, region=ARENA, margin: float = MARGIN_M, triangle: bool = False
) -> np.ndarray:
    """``n`` poses (x, y, 0, heading) uniform in ``region`` and >= ``margin`` from every beacon
    (and inside the beacons' triangle when ``triangle``)."""
    x0, y0, x1, y1 = region
    out = np.empty((0, 4))
    while len(out) < n:
        k = 2 * (n - len(out)) + 8
        xy = np.column_stack([rng.uniform(x0, x1, k), rng.uniform(y0, y1, k)])
        keep = np.min(np.linalg.norm(xy[:, None, :] - TRIANGLE[None, :, :2], axis=-1), axis=1) >= margin
        if triangle:
            keep &= inside_triangle(xy)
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
    """One work unit: ``(region, kind, noise, seed, chunk, trials, methods, simulate_packets)``.

    Returns per-trial arrays: for each method ``err3`` (3-D position error, m), ``errxy``
    (horizontal, m), ``errh`` (|heading error|, rad; NaN when failed) and ``failed``; for each
    setting the planar CRLB ``crlb/<setting>`` (position rms, m) and ``crlbh/<setting>``
    (heading rms, rad) at the true pose.
    """
    region, kind, noise, seed, chunk, trials, methods, simulate_packets = task
    rng = _chunk_rng(seed, chunk)
    layout = enhanced_layout(RADIUS_M)
    model = make_model(kind, noise)
    box, triangle = REGIONS[region]
    poses = sample_poses(rng, trials, box, MARGIN_M, triangle=triangle)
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


def summarize(region: str, method: str, kind: str, noise: float, data: dict) -> dict:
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
        "region": region,
        "method": method,
        "model": kind,
        "sigma": float(noise),
        "unit": "relative" if kind == "webots" else "dB",
        "setting": setting,
        "trials": len(err3),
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
    regions: Sequence[str] = tuple(REGIONS),
) -> list[dict]:
    """Rows (region x noise level x method) of the Monte-Carlo, in that order.

    ``trials`` poses per region and level, the same poses and normal draws at every level of a
    region; deterministic in ``seed`` and independent of ``jobs``.
    """
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    methods, regions = tuple(methods), tuple(regions)
    unknown = set(methods) - set(SETTING)
    if unknown:
        raise ValueError(f"unknown methods {sorted(unknown)}; known: {list(SETTING)}")
    unknown = set(regions) - set(REGIONS)
    if unknown or not regions:
        raise ValueError(f"regions must be some of {list(REGIONS)}, got {list(regions)}")
    levels = [(region, kind, noise) for region in regions for kind, noise in _levels(webots_sigmas, log_sigmas_db)]
    sizes = [min(CHUNK, trials - start) for start in range(0, trials, CHUNK)]
    tasks = [(*level, seed, c, size, methods, simulate_packets) for level in levels for c, size in enumerate(sizes)]
    if jobs <= 1 or len(tasks) <= 1:
        results = [run_chunk(t) for t in tasks]
    else:
        with ProcessPoolExecutor(max_workers=min(jobs, len(tasks))) as pool:
            results = list(pool.map(run_chunk, tasks, chunksize=1))
    rows = []
    per_level = len(sizes)
    for i, (region, kind, noise) in enumerate(levels):
        parts = results[i * per_level : (i + 1) * per_level]
        data = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        rows += [summarize(region, method, kind, noise, data) for method in methods]
    return rows


# --- the issue's reference figures ---------------------------------------------------------------

#: The issue's reference figures at sigma = 0.1 (module docstring), metres.
ISSUE_REFERENCES = {"paper_mean_m": 0.45, "robot_only_m": 0.14, "known_beacons_m": 0.02}
#: What the noise perturbs in the reference protocols (the regions are :data:`REGIONS`).
REFERENCE_NOISE = ("signal", "distance")


@dataclass(frozen=True)
class DistanceNoiseModel(WebotsModel):
    """A hypothesis only (not a radio model of the project): each packet measures the *distance*,
    ``d (1 + sigma n)``, instead of the signal strength ``S (1 + sigma n)``.

    The mean of K packets is ``N(d, sigma^2 d^2 / K)``: range information ``K / (sigma d)^2`` in
    1/m^2, a quarter of the Webots ``(2/d)^2 (K / sigma^2 + 2)`` (there a relative error
    ``sigma`` in ``S = 1 / d^2`` is a relative error ``sigma / 2`` in ``d``), so every bound is
    twice the Webots one.
    """

    def range_information(self, distance: np.ndarray, packets: int | np.ndarray) -> np.ndarray:
        return np.asarray(packets) / np.square(self.sigma * np.asarray(distance))


def centre_receiver_bound(pose: np.ndarray, model, packets: int = PACKETS) -> float:
    """Known-beacon position bound (m, ``sqrt(trace)``) from the centre receiver's three ranges
    alone: ``I = sum_j I_d(d_j) u_j u_j^T`` with ``u_j`` the unit vector from beacon j to the
    robot (the heading does not enter a centre receiver's ranges)."""
    delta = np.asarray(pose[:2], dtype=float) - TRIANGLE[:, :2]
    d = np.linalg.norm(delta, axis=1)
    u = delta / d[:, None]
    information = np.einsum("j,ja,jb->ab", model.range_information(d, packets), u, u)
    return float(np.sqrt(np.trace(np.linalg.inv(information))))


def reference_rows(trials: int = DEFAULT_TRIALS, seed: int = 0, sigma: float = 0.1) -> list[dict]:
    """The issue's reference quantities under each protocol variant (region x noise).

    Per row: the paper method's mean 3-D error; the planar robot-only bound combined over the
    trials as ``sqrt(mean(trace))`` (``robot_only_rms_m``, the bench's ``crlb_m``) and as
    ``mean(sqrt(trace))`` (``robot_only_mean_m``); the known-beacon bound from all receivers
    (``known_rms_m``) and from the centre receiver alone (``known_centre_rms_m``), both
    ``sqrt(mean(trace))``. The two noise variants of a region share poses and normal draws.
    """
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    layout = enhanced_layout(RADIUS_M)
    paper = get_estimator("paper")
    frame = beacon_frame(*TRIANGLE)
    counts = np.full(layout.size, PACKETS)
    rows = []
    for k, (region, (box, triangle)) in enumerate(REGIONS.items()):
        rng = np.random.default_rng(np.random.SeedSequence([seed, 1_000_000 + k]))  # not a bench chunk's stream
        poses = sample_poses(rng, trials, box, MARGIN_M, triangle=triangle)
        distances = true_distances(poses, layout)
        normals = rng.standard_normal(distances.shape)
        truth = frame.to_global(poses[:, :3])
        for noise in REFERENCE_NOISE:
            if noise == "signal":
                model = WebotsModel(sigma=sigma)
                readings = mean_readings(model, distances, normals)
            else:
                model = DistanceNoiseModel(sigma=sigma)
                readings = model.mean_power(distances * (1.0 + sigma / math.sqrt(PACKETS) * normals))
            errors = []
            for t in range(trials):
                observations = {role: BeaconObservation(mean=readings[t, :, j], count=counts) for j, role in enumerate("ABC")}
                fix = paper(Measurement(layout=layout, model=model, observations=observations), planar=True)
                errors.append(np.linalg.norm(fix.position - truth[t]) if fix.ok else np.nan)
            robot = np.array([crlb(TRIANGLE, p, layout, model, PACKETS, "robot-only", True).position_rms_m for p in poses])
            known = np.array([crlb(TRIANGLE, p, layout, model, PACKETS, "known-beacons", True).position_rms_m for p in poses])
            centre = np.array([centre_receiver_bound(p, model) for p in poses])
            rows.append(
                {
                    "region": region,
                    "noise": noise,
                    "sigma": float(sigma),
                    "trials": int(trials),
                    "paper_mean_m": float(np.nanmean(errors)),
                    "robot_only_rms_m": _rms(robot),
                    "robot_only_mean_m": float(np.mean(robot)),
                    "known_rms_m": _rms(known),
                    "known_centre_rms_m": _rms(centre),
                }
            )
    return rows


def format_references(rows: list[dict]) -> str:
    """The reference rows as a text table, the issue's figures first."""
    ref = ISSUE_REFERENCES
    head = (
        f"{'region':<9} {'noise on':<9} {'paper mean':>10} {'robot-only rms':>14} {'robot-only mean':>15} "
        f"{'known rms':>9} {'known, C only':>13}"
    )
    issue = (
        f"{'issue':<9} {'':<9} {ref['paper_mean_m']:>10.2f} {ref['robot_only_m']:>14.2f} {ref['robot_only_m']:>15.2f} "
        f"{ref['known_beacons_m']:>9.2f} {ref['known_beacons_m']:>13.2f}"
    )
    out = [head, issue]
    for r in rows:
        out.append(
            f"{r['region']:<9} {r['noise']:<9} {r['paper_mean_m']:>10.3f} {r['robot_only_rms_m']:>14.3f} "
            f"{r['robot_only_mean_m']:>15.3f} {r['known_rms_m']:>9.4f} {r['known_centre_rms_m']:>13.4f}"
        )
    return "\n".join(out)


# --- targets -----------------------------------------------------------------------------------


def _row(rows: list[dict], region: str, method: str, kind: str, noise: float) -> dict | None:
    return next(
        (
            r
            for r in rows
            if r["region"] == region and r["method"] == method and r["model"] == kind and abs(r["sigma"] - noise) < 1e-12
        ),
        None,
    )


def targets(rows: list[dict], region: str = TARGET_REGION) -> list[dict]:
    """The issue's accuracy targets over ``region``'s rows, each with the measured value and
    whether it is met.

    ml: RMSE <= 1.25 x robot-only CRLB at sigma 0.1..0.3 and mean error >= 3x lower than the
    paper's; surveyed: RMSE <= 1.10 x known-beacon CRLB at sigma 0.1..0.5, and mean error
    >= 20x lower than the paper's at sigma 0.1 (Webots model).
    """
    out = []

    def add(name: str, value: float | None, limit: float, upper: bool) -> None:
        met = value is not None and (value <= limit if upper else value >= limit)
        out.append({"region": region, "target": name, "value": value, "limit": limit, "met": bool(met)})

    def row(method: str, sigma: float) -> dict | None:
        return _row(rows, region, method, "webots", sigma)

    for sigma in (0.1, 0.2, 0.3):
        ml, paper = row("ml", sigma), row("paper", sigma)
        if ml:
            add(f"ml RMSE/CRLB at sigma {sigma} <= 1.25", ml["ratio"], 1.25, True)
        if ml and paper and ml["mean_error_m"]:
            add(f"paper/ml mean error at sigma {sigma} >= 3", paper["mean_error_m"] / ml["mean_error_m"], 3.0, False)
    for sigma in WEBOTS_SIGMAS:
        surveyed = row("surveyed", sigma)
        if surveyed:
            add(f"surveyed RMSE/CRLB at sigma {sigma} <= 1.10", surveyed["ratio"], 1.10, True)
    surveyed, paper = row("surveyed", 0.1), row("paper", 0.1)
    if surveyed and paper and surveyed["mean_error_m"]:
        add("paper/surveyed mean error at sigma 0.1 >= 20", paper["mean_error_m"] / surveyed["mean_error_m"], 20.0, False)
    return out


# --- output -------------------------------------------------------------------------------------


def _f(value: float | None, width: int = 8, digits: int = 3) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:>{width}.{digits}f}"


def format_table(rows: list[dict]) -> str:
    """The rows as a text table."""
    head = (
        f"{'region':<9} {'model':<12} {'noise':>6} {'method':<9} {'fail':>4} {'mean m':>8} {'rmse m':>8} {'xy rmse':>8} "
        f"{'CRLB m':>8} {'ratio':>6} {'hdg rms':>8} {'hdg CRLB':>8}  setting"
    )
    out = [head]
    previous = None
    for row in rows:
        level = (row["region"], row["model"], row["sigma"])
        if previous is not None and level != previous:
            out.append("")
        previous = level
        noise = f"{row['sigma'] * 100:.0f}%" if row["model"] == "webots" else f"{row['sigma']:g}dB"
        out.append(
            f"{row['region']:<9} {row['model']:<12} {noise:>6} {row['method']:<9} {row['failed']:>4} {_f(row['mean_error_m'])} "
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
    parser.add_argument("--trials", type=int, default=DEFAULT_TRIALS, help=f"poses per region and noise level (default {DEFAULT_TRIALS})")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: CPU count)")
    parser.add_argument("--simulate-packets", action="store_true", help="average K simulated packets instead of drawing the mean")
    parser.add_argument(
        "--regions", nargs="+", choices=list(REGIONS), default=list(REGIONS), help="where the poses are drawn (default: all)"
    )
    parser.add_argument("--json", metavar="PATH", type=output_path, help="also write the rows as JSON to PATH")
    parser.add_argument(
        "--references", action="store_true", help="instead: the issue's sigma = 0.1 reference figures under protocol variants"
    )
    args = parser.parse_args(argv)
    if args.trials < 1:
        parser.error("--trials must be >= 1")
    if args.references:
        return _main_references(args)

    start = time.perf_counter()
    args.regions = list(dict.fromkeys(args.regions))  # each region once, in the order given
    rows = accuracy_rows(args.trials, args.seed, args.jobs, simulate_packets=args.simulate_packets, regions=args.regions)
    elapsed = time.perf_counter() - start
    checks = [check for region in args.regions for check in targets(rows, region)]

    print(
        f"Accuracy vs Cramer-Rao bound: 4 m triangle, enhanced layout r = {RADIUS_M} m, K = {PACKETS}, "
        f"{args.trials} trials per region and noise level (seed {args.seed})"
    )
    for region in args.regions:
        (x0, y0, x1, y1), triangle = REGIONS[region]
        where = "inside the beacons' triangle" if triangle else f"in x [{x0:g}, {x1:g}] x y [{y0:g}, {y1:g}] m"
        print(f"  {region}: poses uniform {where}, >= {MARGIN_M} m from every beacon, random heading")
    print("same poses and draws at every level of a region")
    print(
        "readings: " + ("K packets simulated and averaged" if args.simulate_packets else "mean of K packets drawn from its exact distribution")
        + f"; log-distance: p0 {P0_DBM:g} dBm, exponent {EXPONENT:g}"
    )
    print("mean/rmse: 3-D position error; CRLB: planar bound of the method's setting, RMS over the trials; ratio = rmse / CRLB\n")
    print(format_table(rows))
    for region in args.regions:
        if region == TARGET_REGION:
            print(f"\nTargets ({region}: the issue's protocol):")
        else:
            print(f"\nThe same targets over the {region} (beyond the issue's protocol; module docstring):")
        print(format_targets([c for c in checks if c["region"] == region]))
    print(f"\n{elapsed:.1f} s wall, {args.jobs} process(es)")
    if args.json:
        document = {
            "trials": args.trials,
            "seed": args.seed,
            "regions": {r: {"box": list(REGIONS[r][0]), "inside_triangle": REGIONS[r][1]} for r in args.regions},
            "target_region": TARGET_REGION,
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


def _main_references(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    rows = reference_rows(args.trials, args.seed)
    elapsed = time.perf_counter() - start
    print(
        f"The issue's reference figures (sigma 0.1, K = {PACKETS}, enhanced layout) under protocol variants, "
        f"{args.trials} poses per region (seed {args.seed}), >= {MARGIN_M} m from every beacon"
    )
    print("paper: mean 3-D error of the paper method; bounds: planar position CRLB, m (module docstring)\n")
    print(format_references(rows))
    print(f"\n{elapsed:.1f} s wall")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"trials": args.trials, "seed": args.seed, "issue": ISSUE_REFERENCES, "rows": rows, "wall_s": elapsed}, fh, indent=2)
            fh.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
