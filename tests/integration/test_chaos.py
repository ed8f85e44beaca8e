"""A small fault campaign on real runs (tools/chaos.py): every invariant holds after each."""

from __future__ import annotations

import io
import json

import pytest

from helpers.tools import load_tool

pytestmark = pytest.mark.integration

chaos = load_tool("chaos")


def test_a_small_campaign_breaks_no_invariant(tmp_path):
    # Seeds 3 and 4: a killed agent, recorder and beacon (so a failover) with forged and garbage
    # input; then, where namespaces can be made, a link cut on a multi-host run (security on, so
    # the outside client is refused), else more of the other kinds.
    out = io.StringIO()
    result = chaos.campaign(2, 3, tmp_path, out=out)
    json.dumps(result)  # what --json writes
    assert [r["seed"] for r in result["runs"]] == [3, 4]
    for run in result["runs"]:
        assert len(run["faults"]) >= 3 and run["state"] in ("finished", "incomplete")
        assert run["injector"] == "connected" or run["injector"].startswith("refused")
    found = {r["seed"]: r["violations"] for r in result["runs"] if r["violations"]}
    assert not found, "violations:\n" + "\n".join(f"seed {s}: {v}" for s, vs in found.items() for v in vs) + "\n" + out.getvalue()
    assert result["totals"]["runs"] == 2 and result["totals"]["violations"] == 0
    assert set(result["skipped_kinds"]) <= {"link-cut"}
