"""Real separate hosts: network namespaces made by the test, joined by a bridge (veth pairs,
own addresses), skipped with the reason where namespaces cannot be made; and a host behind a
remote shell, with a stand-in for ssh."""

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass

import pytest

from swarm.core.scenario import load_scenario
from swarm.core.sim import run_batch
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


# --- a host behind a remote shell (ssh): a stand-in that behaves like one ----------------------

FAKE_SSH = """#!/bin/sh
# ssh HOST COMMAND...: the arguments, joined by spaces, run in a shell on the far side, and the
# client's signals never reach that process (here: a child it waits for, keeping its stdin).
shift
exec 3<&0  # a background job's stdin would be /dev/null: hand it the client's on fd 3
sh -c "$*" <&3 3<&- &
wait
"""


def remote_hosts_file(tmp_path):
    ssh = tmp_path / "fake-ssh"
    ssh.write_text(FAKE_SSH)
    ssh.chmod(0o755)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    hosts = tmp_path / "hosts.toml"
    hosts.write_text(f'port = {port}\n[[hosts]]\nname = "far"\nprefix = "{ssh} far"\nremote = true\naddress = "127.0.0.1"\n')
    return hosts


def processes_of_run(run_id: str) -> list[int]:
    """Pids of live processes whose command line names ``run_id``."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                cmdline = open(f"/proc/{entry}/cmdline", "rb").read()
            except OSError:
                continue
            if run_id.encode() in cmdline:
                found.append(int(entry))
    return found


def test_a_remote_shell_gets_every_argument_whole(tmp_path):
    # Spaces and quotes in a --set value were split by the far side's shell: the medium refused
    # "= 100000, action = kill, ..." as arguments.
    overrides = ["agent.fixes=2", 'faults=[{tick = 100000, action = "kill", target = "r2"}]']
    with launched(overrides=overrides, record=tmp_path / "s.rrd", hosts=remote_hosts_file(tmp_path)) as run:
        assert run.wait_finished(timeout_s=120)
        assert run.stop() == 0
    batch = run_batch(load_scenario(overrides=overrides))
    key = lambda f: (f["tick"], f["robot"])  # noqa: E731
    assert sorted(run.summary["fixes"], key=key) == sorted((r.to_dict() for r in batch.fixes), key=key)


def test_processes_behind_a_remote_shell_end_with_the_launcher(tmp_path):
    # Killing the launcher killed only the local shell clients: the far processes lived on.
    launcher = subprocess.Popen(
        [sys.executable, "-m", "swarm.cli", "launch", "--hosts", str(remote_hosts_file(tmp_path)),
         "--record", str(tmp_path / "s.rrd"), "--realtime", "1.0", "--set", "agent.fixes=50"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )
    try:
        first = launcher.stdout.readline()
        assert first.startswith("swarm: run "), first
        run_id = first.split()[2]
        deadline = time.monotonic() + 60
        while len(processes_of_run(run_id)) < 8:  # router, medium, recorder, 5 robots
            assert time.monotonic() < deadline, processes_of_run(run_id)
            time.sleep(0.1)
        launcher.kill()
        launcher.wait()
        deadline = time.monotonic() + 30  # each far process stops as on SIGTERM once its stdin closes
        while processes_of_run(run_id):
            if time.monotonic() > deadline:
                left = processes_of_run(run_id)
                for pid in left:
                    os.kill(pid, signal.SIGKILL)
                pytest.fail(f"left running: {left}")
            time.sleep(0.1)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
