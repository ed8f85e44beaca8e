"""Cooperative localization benchmark: how much of a swarm the beacons' frame reaches, and how
close the cooperative fixes come to the network's Cramer-Rao bound.

For each noise level (Webots model, ``radio.sigma``) and seed it runs the shipped
``cooperative`` scenario in the batch simulator (the code ``swarm launch`` runs): 30 static
agents over 20 m x 16 m, three beacons in the middle, 7 m of radio range
(:mod:`swarm.core.programs.cooperative`). Each agent's last fix counts:

- ``localized_fraction``: the agents with a fix; ``baseline_localized_fraction`` the same with
  ``cooperate = false`` (the beacons alone, the same program and solver otherwise);
- ``mean_error_m``, ``rmse_m``: the localized agents' position errors;
- ``crlb_m``: the network CRLB (:func:`swarm.core.tracking.network_crlb`): the Fisher
  information of every range the agents measured in the run (every packet each agent's centre
  receiver averaged, from the beacons, whose coordinates are known, and from its neighbours,
  whose positions are unknown too), RMS over the localized agents; ``ratio = rmse_m / crlb_m``.

One row per noise level, the seeds pooled.

    python tools/bench_cooperative.py [--quick] [--seeds N] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from swarm.core.scenario import load_scenario, signal_model  # noqa: E402
from swarm.core.sim import run_batch  # noqa: E402
from swarm.core.tracking import network_crlb  # noqa: E402
from swarm.runtime.process import output_path  # noqa: E402

SIGMAS = (0.1, 0.2, 0.3)


class Links:
    """Packets each agent's centre receiver heard from each node, over the run (an ``observe``
    of :func:`run_batch`): beacon packets once their coordinates are announced, and messages."""

    def __init__(self, scenario) -> None:
        self.index = {r.id: i for i, r in enumerate(scenario.robots)}
        self.role_holder = {r.role[-1]: r.id for r in scenario.robots if r.role.startswith("beacon")}
        self.agents = {r.id for r in scenario.robots if r.role == "agent"}
        self.centre = {r.id: scenario.layout_of(r).centre_index for r in scenario.robots}
        self.packets: Counter[tuple[str, str]] = Counter()

    def __call__(self, tick: int, truth, inboxes) -> None:
        for rid, inbox in inboxes.items():
            if rid not in self.agents or not inbox.sources:
                continue
            start = 0
            for source in inbox.sources:
                readings = inbox.readings[start:start + source.count, self.centre[rid]]
                start += source.count
                if source.role and source.role not in inbox.coordinates:
                    continue  # beacon packets before the survey announced their coordinates
                self.packets[rid, self.role_holder.get(source.role, source.sender)] += int(np.isfinite(readings).sum())


def cooperative_run(sigma: float, seed: int, cooperate: bool = True) -> dict:
    overrides = [f"radio.sigma={sigma}", f"seed={seed}", f"agent.params.cooperate={str(cooperate).lower()}"]
    scenario = load_scenario("cooperative", overrides)
    links = Links(scenario)
    result = run_batch(scenario, observe=links)
    agents = [r for r in scenario.robots if r.role == "agent"]
    last = {}
    for fix in result.fixes:
        if fix.reason is None:
            last[fix.robot] = fix
    out = {"agents": len(agents), "localized": len(last), "errors": [f.error_m for f in last.values()]}
    if cooperate:
        out["bounds"] = bounds_of(scenario, links, agents, sorted(last))
    return out


def bounds_of(scenario, links: Links, agents, localized: list[str]) -> list[float]:
    """The network CRLB of each localized agent (module docstring)."""
    order = {a.id: k for k, a in enumerate(agents)}
    beacons = [r for r in scenario.robots if r.role.startswith("beacon")]
    beacon_order = {b.id: len(agents) + k for k, b in enumerate(beacons)}
    edges = [(order[i], order.get(j, beacon_order.get(j)), n) for (i, j), n in links.packets.items() if n]
    model = signal_model(scenario.radio, scenario.beacons.tx_power)
    bound = network_crlb(np.array([a.position[:2] for a in agents]), np.array([b.position[:2] for b in beacons]),
                         edges, model)
    return [float(bound[order[rid]]) for rid in localized]


def row(sigma: float, seeds: int) -> dict:
    runs = [cooperative_run(sigma, seed) for seed in range(1, seeds + 1)]
    alone = [cooperative_run(sigma, seed, cooperate=False) for seed in range(1, seeds + 1)]
    errors = np.array(sum((r["errors"] for r in runs), []))
    bounds = np.array(sum((r["bounds"] for r in runs), []))
    agents = sum(r["agents"] for r in runs)
    rmse, crlb = float(np.sqrt(np.mean(errors**2))), float(np.sqrt(np.mean(bounds**2)))
    return {
        "sigma": sigma, "model": "webots", "runs": seeds, "agents": agents // seeds,
        "localized_fraction": sum(r["localized"] for r in runs) / agents,
        "mean_error_m": float(errors.mean()), "rmse_m": rmse, "crlb_m": crlb, "ratio": rmse / crlb,
        "baseline_localized_fraction": sum(r["localized"] for r in alone) / agents,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="2 seeds per noise level (under a minute)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per noise level (default 5, --quick 2)")
    parser.add_argument("--json", default=None, type=output_path, help='write {"rows": [...]} here')
    args = parser.parse_args(argv)
    seeds = args.seeds or (2 if args.quick else 5)
    started = time.monotonic()
    print(f"bench_cooperative: shipped scenario 'cooperative', Webots model, sigma {list(SIGMAS)}, {seeds} seeds each")
    print(f"{'sigma':>5} {'localized':>9} {'mean err m':>10} {'RMSE m':>8} {'CRLB m':>8} {'ratio':>6} {'beacons alone':>13}")
    rows = []
    for sigma in SIGMAS:
        result = row(sigma, seeds)
        rows.append(result)
        print(f"{sigma:>5.1f} {result['localized_fraction']:>9.0%} {result['mean_error_m']:>10.4f} {result['rmse_m']:>8.4f} "
              f"{result['crlb_m']:>8.4f} {result['ratio']:>6.2f} {result['baseline_localized_fraction']:>13.0%}", flush=True)
    print(f"bench_cooperative: {time.monotonic() - started:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
