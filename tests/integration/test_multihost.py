"""Real separate hosts: network namespaces made by the test, joined by a bridge (veth pairs,
own addresses). Skipped, with the reason, where namespaces cannot be made."""

import os
import secrets
import shutil
import subprocess
from dataclasses import dataclass

import pytest

from swarm.config import load_scenario
from swarm.sim import run_batch
from swarm.testing import launched

pytestmark = pytest.mark.integration


def sh(*args: str) -> None:
    subprocess.run(args, check=True, capture_output=True, timeout=30)


@dataclass
class Lab:
    namespaces: list[str]
    addresses: list[str]
    links: list[str]  # each namespace's veth end on the bridge side

    def hosts_file(self, path, runs: list[list[str]], port: int = 7447):
        lines = [f"port = {port}"]
        for ns, address, what, link in zip(self.namespaces, self.addresses, runs, self.links):
            lines += ["[[hosts]]", f'name = "{ns}"', f'prefix = "ip netns exec {ns}"', f'address = "{address}"',
                      f"runs = {what!r}".replace("'", '"'),
                      f'cut = "ip link set {link} down"', f'restore = "ip link set {link} up"']
        path.write_text("\n".join(lines) + "\n")
        return path


@pytest.fixture
def lab():
    """Three hosts h1..h3 in their own network namespaces on one bridge."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2")
    tag = secrets.token_hex(2)
    subnet = f"10.77.{int(tag, 16) % 250}"
    bridge = f"sw{tag}br"
    namespaces = [f"sw{tag}h{i}" for i in (1, 2, 3)]
    links = [f"v{tag}{i}a" for i in (1, 2, 3)]
    made = []
    try:
        try:
            sh("ip", "link", "add", bridge, "type", "bridge")
        except subprocess.CalledProcessError as exc:
            pytest.skip(f"cannot make a bridge here: {exc.stderr.decode().strip()}")
        made.append(("link", bridge))
        sh("ip", "addr", "add", f"{subnet}.254/24", "dev", bridge)
        sh("ip", "link", "set", bridge, "up")
        for i, (ns, link) in enumerate(zip(namespaces, links), start=1):
            sh("ip", "netns", "add", ns)
            made.append(("netns", ns))
            inner = f"v{tag}{i}b"
            sh("ip", "link", "add", link, "type", "veth", "peer", "name", inner)
            sh("ip", "link", "set", inner, "netns", ns)
            sh("ip", "link", "set", link, "master", bridge, "up")
            sh("ip", "-n", ns, "addr", "add", f"{subnet}.{i}/24", "dev", inner)
            sh("ip", "-n", ns, "link", "set", inner, "up")
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        yield Lab(namespaces, [f"{subnet}.{i}" for i in (1, 2, 3)], links)
    finally:
        for kind, name in reversed(made):
            subprocess.run(["ip", kind, "del", name], capture_output=True, timeout=30)


def test_services_beacons_and_agents_on_three_hosts_give_the_single_host_fixes(lab, tmp_path):
    hosts = lab.hosts_file(tmp_path / "hosts.toml", [["services"], ["beacons"], ["agents"]])
    overrides = ["agent.fixes=3"]
    with launched(overrides=overrides, record=tmp_path / "s.rrd", hosts=hosts) as run:
        assert run.wait_finished(timeout_s=120)
        assert run.stop() == 0
    names = {p["name"] for p in run.summary["processes"]}
    assert {f"router-{ns}" for ns in lab.namespaces} <= names
    batch = run_batch(load_scenario(overrides=overrides))
    key = lambda f: (f["tick"], f["robot"])  # noqa: E731
    assert sorted(run.summary["fixes"], key=key) == sorted((r.to_dict() for r in batch.fixes), key=key)


def test_a_cut_link_drops_that_hosts_robots_and_restoring_it_lets_them_rejoin(lab, tmp_path):
    # r1 alone on the third host; everything else on the first two. The cut and the restore are
    # scenario data: [[faults]] with the hosts file's cut/restore commands, 4 s apart (lease 1 s).
    hosts = lab.hosts_file(tmp_path / "hosts.toml", [["services"], ["beacons", "r2"], ["r1"]])
    third = lab.namespaces[2]
    faults = (f'faults=[{{tick = 300, action = "cut", target = "{third}"}}, '
              f'{{tick = 700, action = "restore", target = "{third}"}}]')
    overrides = ["agent.fixes=6", "lease_ms=1000", faults]
    with launched(overrides=overrides, record=tmp_path / "s.rrd", hosts=hosts, realtime=1.0) as run:
        assert run.wait_finished(timeout_s=180)
        assert run.stop() == 0
    events = run.summary["events"]
    kinds = [(e["kind"], e["robot"]) for e in events]
    assert ("fault", third) in kinds and ("robot-lost", "r1") in kinds and ("robot-rejoined", "r1") in kinds
    lost = next(e["tick"] for e in events if e["kind"] == "robot-lost" and e["robot"] == "r1")
    rejoined = next(e["tick"] for e in events if e["kind"] == "robot-rejoined" and e["robot"] == "r1")
    assert 300 <= lost < rejoined
    r1 = [f for f in run.summary["fixes"] if f["robot"] == "r1"]
    assert any(f["tick"] < lost for f in r1) and any(f["tick"] > rejoined for f in r1)
