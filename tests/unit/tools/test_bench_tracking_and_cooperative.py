"""tools/bench_tracking.py and tools/bench_cooperative.py: their JSON contract, on one seed."""

import json

from helpers.tools import load_tool

TRACKING_KEYS = {"setting", "sigma", "rmse_m", "pcrlb_m", "ratio", "nees_ratio", "pose_rate_hz",
                 "baseline_pose_rate_hz", "baseline_rmse_m"}
COOPERATIVE_KEYS = {"sigma", "localized_fraction", "mean_error_m", "rmse_m", "crlb_m", "ratio",
                    "baseline_localized_fraction"}


def test_bench_tracking_writes_a_row_per_noise_level_against_its_bound_and_the_stop_and_listen_agent(tmp_path, capsys):
    out = tmp_path / "tracking.json"
    assert load_tool("bench_tracking").main(["--seeds", "1", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["setting"], r["sigma"]) for r in rows] == [("surveyed", 0.1), ("surveyed", 0.2), ("surveyed", 0.3)]
    for row in rows:
        assert TRACKING_KEYS <= set(row)
        assert abs(row["ratio"] - row["rmse_m"] / row["pcrlb_m"]) < 1e-12
        assert 0.8 < row["ratio"] < 2.0 and 0.5 < row["nees_ratio"] < 2.0  # near its bound, and consistent
        assert row["pose_rate_hz"] >= 10 * row["baseline_pose_rate_hz"] and row["rmse_m"] < row["baseline_rmse_m"]
    assert rows[0]["pcrlb_m"] < rows[1]["pcrlb_m"] < rows[2]["pcrlb_m"]  # more noise, a higher bound
    assert "robot-only: no rows" in capsys.readouterr().out


def test_bench_cooperative_writes_a_row_per_noise_level_against_the_network_crlb(tmp_path):
    out = tmp_path / "cooperative.json"
    assert load_tool("bench_cooperative").main(["--seeds", "1", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["sigma"] for r in rows] == [0.1, 0.2, 0.3]
    for row in rows:
        assert COOPERATIVE_KEYS <= set(row)
        assert abs(row["ratio"] - row["rmse_m"] / row["crlb_m"]) < 1e-12
        assert row["localized_fraction"] > row["baseline_localized_fraction"]
        assert 0.8 < row["ratio"] < 3.0
