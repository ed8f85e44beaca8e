"""Tracking benchmark: the tracking agent's error against its posterior Cramer-Rao bound, and
against what the paper's stop-and-listen agent offers between its fixes.

For each noise level (Webots model, ``radio.sigma``) and seed it runs the shipped ``tracking``
scenario in the batch simulator (the same code ``swarm launch`` runs) twice:

- the tracking agents (:mod:`swarm.core.programs.tracking`): every pose they publish after their
  first fix is scored against the truth of its tick. ``rmse_m`` is the position RMSE over those
  poses, ``nees_ratio`` the mean NEES over ``(x, y, heading)`` divided by 3, ``pose_rate_hz``
  the poses per sim second. ``pcrlb_m`` is the posterior Cramer-Rao bound (Tichavsky,
  Muravchik & Nehorai 1998; :mod:`swarm.core.tracking.pcrlb`) at the same instants, for the same
  true trajectory, odometry noise and readings (the packets each receiver heard, from the
  beacon it listened to), starting from the information of the first fix's K packets; since
  each published pose is a prediction from the readings of the ticks before, the bound is the
  predicted one. ``ratio = rmse_m / pcrlb_m``.
- the paper's agent on the same scenario and seed (``localizer = "surveyed"``, the same arena,
  motors and odometry): ``baseline_pose_rate_hz`` its fixes per sim second, and
  ``baseline_rmse_m`` its error at the tracking agents' instants when a user reads its latest
  fix (held until the next), against where it truly is then.

One row per setting and noise level, the runs of all seeds and agents pooled. Only the surveyed
setting has rows: in the paper's robot-only setting the beacons' coordinates are unknown and the
filter has nothing to fuse readings against (module docstring of the tracking agent).

    python tools/bench_tracking.py [--quick] [--seeds N] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from swarm.core.estimators import BEACON_ROLES  # noqa: E402
from swarm.core.geometry import wrap_angle  # noqa: E402
from swarm.core.scenario import load_scenario, signal_model  # noqa: E402
from swarm.core.sim import run_batch  # noqa: E402
from swarm.core.tracking import OdometryNoise, jacobians, measurement_information  # noqa: E402
from swarm.core.tracking.pcrlb import trajectory_pcrlb  # noqa: E402
from swarm.runtime.process import output_path  # noqa: E402

SIGMAS = (0.1, 0.2, 0.3)
BUILTIN_AGENT = "swarm.core.programs.agent:AgentProgram"


class Trace:
    """Every tick's truth (global frame) and, per robot, the channel it heard and how many
    packets per receiver of the beacon on it (an ``observe`` of :func:`run_batch`)."""

    def __init__(self, beacon_channels: dict[str, int]) -> None:
        self.role_of = {channel: role for role, channel in beacon_channels.items()}
        self.truth: list[np.ndarray] = []
        self.heard: list[dict[str, tuple[int, np.ndarray]]] = []

    def __call__(self, tick: int, truth: np.ndarray, inboxes) -> None:
        self.truth.append(truth.copy())
        self.heard.append({rid: (inbox.channel, inbox.mean(role=self.role_of.get(inbox.channel, "-"))[1])
                           for rid, inbox in inboxes.items()})


def run_traced(scenario):
    trace = Trace(scenario.beacon_channels)
    return run_batch(scenario, observe=trace), trace


def increments_of(poses: np.ndarray) -> np.ndarray:
    """True odometry ``(d, dh)`` between consecutive poses (x, y, h): the unicycle's
    ``d = dx cos h + dy sin h``, ``dh = wrap(h' - h)``."""
    dx, dy = np.diff(poses[:, 0]), np.diff(poses[:, 1])
    heading = poses[:-1, 2]
    return np.stack([dx * np.cos(heading) + dy * np.sin(heading), wrap_angle(np.diff(poses[:, 2]))], axis=1)


def predicted_bounds(scenario, trace: Trace, robot: int, rid: str, start: int, ticks: list[int]) -> np.ndarray:
    """The predicted PCRLB (3 x 3) of robot ``rid`` at each of ``ticks`` (module docstring)."""
    layout = scenario.layout_of(scenario.robots[robot])
    model = signal_model(scenario.radio, scenario.beacons.tx_power)
    motion = scenario.agent.motion
    noise = OdometryNoise(motion.odometry_sigma, motion.odometry_sigma, motion.odometry_drift_rad_per_m)
    beacons = {r.role[-1]: i for i, r in enumerate(scenario.robots) if r.role.startswith("beacon")}
    end = max(ticks)
    poses = np.array([trace.truth[t][robot][[0, 1, 3]] for t in range(start, end + 1)])
    increments = increments_of(poses)
    heard = []
    for t in range(start, end + 1):  # readings taken at tick t arrive in the inbox of t + 1
        channel, packets = trace.heard[t + 1][rid] if t + 1 < len(trace.heard) else (-1, None)
        role = trace.role_of.get(channel)
        heard.append([] if role is None else [(trace.truth[t][beacons[role]][:2], packets)])
    # The first fix: K packets of each beacon at every receiver, standing at the start.
    first = np.full(layout.size, scenario.agent.packets_per_source)
    prior = sum(measurement_information(poses[0], trace.truth[start][beacons[r]][:2], first, layout, model)
                for r in BEACON_ROLES)
    filtered = trajectory_pcrlb(poses, increments, heard, layout, model, noise, prior)
    out = []
    for t in ticks:  # the pose published at t predicts from the readings up to t - 1:
        k = t - start  # (Q + F J^-1 F^T)^-1 is the information of that prediction, so its bound is
        f, g = jacobians(poses[k - 1], increments[k - 1])  # Q + F B F^T, B the filtering bound at k - 1
        out.append(g @ noise.increment_covariance(increments[k - 1]) @ g.T + f @ filtered[k - 1] @ f.T)
    return np.array(out)


def tracking_run(sigma: float, seed: int) -> dict:
    """One run of the tracking agents and one of the paper's agent; the pooled figures."""
    overrides = [f"radio.sigma={sigma}", f"seed={seed}"]
    scenario = load_scenario("tracking", overrides)
    result, trace = run_traced(scenario)
    errors, nees, bound_var, instants, published_s = [], [], [], {}, 0.0
    for robot, config in enumerate(scenario.robots):
        if config.role != "agent":
            continue
        mine = [f for f in result.fixes if f.robot == config.id]
        tracked = [f for f in mine if f.method == "tracking"]
        start = mine[0].tick  # its first fix, standing still; then the filter's poses
        ticks = [f.tick for f in tracked]
        bounds = predicted_bounds(scenario, trace, robot, config.id, start, ticks)
        for f, bound in zip(tracked, bounds):
            error = np.array([f.estimate[0] - f.truth[0], f.estimate[1] - f.truth[1], f.heading_error_rad])
            covariance = np.asarray(f.covariance)[np.ix_([0, 1, 3], [0, 1, 3])]
            errors.append(f.error_m)
            nees.append(float(error @ np.linalg.solve(covariance, error)))
            bound_var.append(bound[0, 0] + bound[1, 1])
        instants[config.id] = ticks
        published_s += (ticks[-1] - start) * scenario.dt_s
    baseline = baseline_run(scenario, overrides, instants)
    return {"errors": errors, "nees": nees, "bound_var": bound_var, "poses": sum(map(len, instants.values())),
            "published_s": published_s, **baseline}


def baseline_run(tracking, overrides: list[str], instants: dict[str, list[int]]) -> dict:
    """The paper's agent on the same scenario: its held fix's error at the given instants."""
    last = max(max(t) for t in instants.values())
    scenario = load_scenario("tracking", [*overrides, f'agent.program="{BUILTIN_AGENT}"', "agent.params={}",
                                          "agent.fixes=100000", f"max_ticks={last + 1}"])
    result, trace = run_traced(scenario)
    index = {r.id: i for i, r in enumerate(scenario.robots)}
    errors, fixes, seconds = [], 0, 0.0
    for rid, ticks in instants.items():
        mine = [f for f in result.fixes if f.robot == rid and f.estimate is not None]
        fixes += len([f for f in mine if ticks[0] <= f.tick <= ticks[-1]])
        seconds += (ticks[-1] - ticks[0]) * scenario.dt_s
        for t in ticks:
            held = [f for f in mine if f.tick <= t]
            if held:
                truth = trace.truth[t][index[rid]]
                errors.append(float(np.hypot(held[-1].estimate[0] - truth[0], held[-1].estimate[1] - truth[1])))
    return {"baseline_errors": errors, "baseline_fixes": fixes, "baseline_s": seconds}


def row(sigma: float, runs: list[dict]) -> dict:
    pooled = {key: sum((r[key] for r in runs), []) for key in ("errors", "nees", "bound_var", "baseline_errors")}
    rmse = float(np.sqrt(np.mean(np.square(pooled["errors"]))))
    pcrlb = float(np.sqrt(np.mean(pooled["bound_var"])))
    return {
        "setting": "surveyed", "sigma": sigma, "model": "webots", "runs": len(runs),
        "rmse_m": rmse, "pcrlb_m": pcrlb, "ratio": rmse / pcrlb,
        "nees_ratio": float(np.mean(pooled["nees"]) / 3.0),
        "pose_rate_hz": sum(r["poses"] for r in runs) / sum(r["published_s"] for r in runs),
        "baseline_pose_rate_hz": sum(r["baseline_fixes"] for r in runs) / sum(r["baseline_s"] for r in runs),
        "baseline_rmse_m": float(np.sqrt(np.mean(np.square(pooled["baseline_errors"])))),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="2 seeds per noise level (under a minute)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per noise level (default 5, --quick 2)")
    parser.add_argument("--json", default=None, type=output_path, help='write {"rows": [...]} here')
    args = parser.parse_args(argv)
    seeds = args.seeds or (2 if args.quick else 5)
    started = time.monotonic()
    print(f"bench_tracking: shipped scenario 'tracking', Webots model, sigma {list(SIGMAS)}, {seeds} seeds each")
    print(f"{'setting':<9} {'sigma':>5} {'RMSE m':>8} {'PCRLB m':>8} {'ratio':>6} {'NEES/dof':>8} {'rate Hz':>7} "
          f"{'stop-and-listen: rate Hz':>24} {'held-fix RMSE m':>15}")
    rows = []
    for sigma in SIGMAS:
        result = row(sigma, [tracking_run(sigma, seed) for seed in range(1, seeds + 1)])
        rows.append(result)
        print(f"{result['setting']:<9} {sigma:>5.1f} {result['rmse_m']:>8.4f} {result['pcrlb_m']:>8.4f} {result['ratio']:>6.2f} "
              f"{result['nees_ratio']:>8.2f} {result['pose_rate_hz']:>7.1f} {result['baseline_pose_rate_hz']:>24.2f} "
              f"{result['baseline_rmse_m']:>15.3f}", flush=True)
    print("robot-only: no rows; the filter needs the beacons' coordinates (see the tracking agent's docstring)")
    print(f"bench_tracking: {time.monotonic() - started:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
