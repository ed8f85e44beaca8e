"""Authentication and the generated ACL on a real run: on by default, nobody without the run's
credentials gets in, and robots can only speak as themselves."""

import contextlib
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm.wire import codec
from swarm.wire.bus import Bus, BusConfig, BusError
from swarm.core.scenario import load_scenario
from swarm.wire.keys import Keys
from swarm.core.messages import Burst, Inbox, Reply
from services.launcher.plan import INSECURE_WARNING
from swarm.runtime.security import read_credentials
from swarm.core.sim import run_batch

pytestmark = pytest.mark.integration

SECURE = ["agent.fixes=3", "security.enabled=true"]
SPOOF_TICK = 10**9  # a tick no real message carries


@contextlib.contextmanager
def watched_robot_session(run, robot: str = "r2"):
    """``(heard, session)``: a session with ``robot``'s valid credentials, and the list of
    ``(key, payload)`` a service session subscribed to the whole run hears meanwhile."""
    folder = run.launcher.log_dir / "security"
    creds = read_credentials(folder / f"{robot}.credentials.json")
    service = read_credentials(folder / "launcher.credentials.json")
    heard = []
    with Bus(BusConfig(connect=(run.endpoint,), user=service.user, password=service.password)) as watcher:
        watcher.subscribe(Keys(run.run_id).everything, lambda key, payload: heard.append((key, payload)))
        with Bus(BusConfig(connect=(run.endpoint,), user=creds.user, password=creds.password)) as session:
            yield heard, session


def test_a_robot_with_valid_credentials_cannot_pose_as_a_beacon_and_a_wrong_password_is_refused(swarm_launch):
    run = swarm_launch(overrides=SECURE)
    keys = Keys(run.run_id)
    folder = run.launcher.log_dir / "security"
    r2 = read_credentials(folder / "r2.credentials.json")
    with watched_robot_session(run) as (heard, spoofer):
        spoofer.put(keys.tx(1, "A"), codec.encode_burst("A", SPOOF_TICK, 0, Burst(1, (0,), "beacon", "A")))
        spoofer.put(keys.reply("A"), codec.encode_reply(Reply("A", SPOOF_TICK)))
        spoofer.put(keys.truth, codec.encode_truth(SPOOF_TICK, ["A"], ["beacon-A"], [[9.0, 9.0, 0.0, 0.0]]))
        spoofer.put(keys.pose("r1"), b"not even msgpack")
        # Positive control: on its own key the same session does get through, and is counted.
        spoofer.put(keys.reply("r2"), b"\xc1 malformed")
        assert run.wait_finished(timeout_s=120)
        with pytest.raises(BusError):
            Bus(BusConfig(connect=(run.endpoint,), user=r2.user, password="wrong", connect_timeout_ms=1500))
    assert run.stop() == 0

    # The watcher heard the control message, sent after the spoofs on the same session, so it
    # would have heard the spoofs had the router let them through.
    assert (keys.reply("r2"), b"\xc1 malformed") in heard
    def tick_of(key, payload):
        kind = keys.parse(key)[0]
        decode = {"tx": lambda p: codec.decode_burst(p)[1], "reply": lambda p: codec.decode_reply(p)[0].tick,
                  "truth": lambda p: codec.decode_truth(p)[0]}.get(kind)
        try:
            return decode(payload) if decode else None
        except codec.CodecError:
            return None

    assert not [key for key, payload in heard if tick_of(key, payload) == SPOOF_TICK]
    assert not [key for key, payload in heard if payload == b"not even msgpack"]
    summary = run.summary
    assert summary["rejections"].get("malformed", 0) >= 1  # the control message reached the medium
    assert "mismatch" not in summary["rejections"] and "unknown-robot" not in summary["rejections"]
    batch = run_batch(load_scenario(overrides=SECURE))
    assert sorted(f["estimate"] for f in summary["fixes"]) == sorted(f.to_dict()["estimate"] for f in batch.fixes)
    assert_private(folder)


def assert_private(folder: Path) -> None:
    """``folder`` and everything in it are this user's and open to nobody else."""
    for path in [folder, *folder.rglob("*")]:
        mode = path.stat().st_mode
        assert mode & 0o077 == 0, (path, oct(mode))
        assert path.stat().st_uid == folder.parent.stat().st_uid
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700


def test_a_robot_with_valid_credentials_cannot_stop_the_run_or_fill_its_own_inbox(swarm_launch):
    """The robots only hear the control key and their inbox: a robot's credentials putting
    ``shutdown`` on control must not abort the run, nor reach any process."""
    run = swarm_launch(overrides=SECURE)
    keys = Keys(run.run_id)
    marker = (keys.reply("r2"), b"\xc1 malformed")
    with watched_robot_session(run) as (heard, robot):
        robot.put(keys.control, codec.encode_control("shutdown"))
        robot.put(keys.rx("r2"), b"not an inbox")
        # Positive control, after the forbidden puts on the same session: once the watcher has
        # heard it, the router has handled (and dropped) the ones before it.
        robot.put(*marker)
        deadline = time.monotonic() + 30
        while marker not in heard:
            assert time.monotonic() < deadline, "the robot's own reply never arrived"
            run.launcher.poll(0.05)
        assert run.wait_finished(timeout_s=120)
    assert run.stop() == 0

    # The watcher was closed before run.stop() sent the launcher's own shutdown.
    assert (keys.control, codec.encode_control("shutdown")) not in heard
    assert (keys.rx("r2"), b"not an inbox") not in heard
    summary = run.summary
    assert summary["state"] == "finished", summary["detail"]
    assert not summary["crashed"]
    assert summary["rejections"].get("malformed", 0) >= 1  # the positive control reached the medium
    assert len(summary["fixes"]) == len(run_batch(load_scenario(overrides=SECURE)).fixes)


def test_mutual_tls_refuses_plain_tcp_and_clients_without_a_certificate(swarm_launch):
    overrides = ["agent.fixes=3", "security.tls=true"]  # mtls follows tls unless set
    run = swarm_launch(overrides=overrides)
    assert run.endpoint.startswith("tls/127.0.0.1:")
    tls = run.launcher.log_dir / "security" / "tls"
    with pytest.raises(BusError):  # the same port, without TLS
        Bus(BusConfig(connect=(run.endpoint.replace("tls/", "tcp/"),), connect_timeout_ms=1500))
    with pytest.raises(BusError):  # TLS that trusts the router, but presents no certificate
        Bus(BusConfig(connect=(run.endpoint,), tls_ca=str(tls / "ca.pem"), connect_timeout_ms=1500))
    with pytest.raises(BusError):  # the run's certificate, but no credentials (authentication is on too)
        Bus(BusConfig(connect=(run.endpoint,), tls_ca=str(tls / "ca.pem"), tls_client_certificate=str(tls / "client.pem"),
                      tls_client_key=str(tls / "client.key"), connect_timeout_ms=1500))
    with Bus(run.launcher.service_bus_config()):
        pass  # with the run's certificate and a login of the run it connects
    assert_private(run.launcher.log_dir / "security")
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 0
    batch = run_batch(load_scenario(overrides=overrides))
    assert sorted(f["estimate"] for f in run.summary["fixes"]) == sorted(f.to_dict()["estimate"] for f in batch.fixes)


FORGED_TICK = 10**6  # far ahead: a robot that took it would wait for that tick forever


@pytest.mark.parametrize("transport", ["router", "embedded"])
def test_by_default_a_client_without_the_runs_credentials_cannot_connect_or_put_anything(swarm_launch, transport):
    # Security used to be off on loopback: any local process could stop the run or stall a robot.
    overrides = ["agent.fixes=3"]
    run = swarm_launch(overrides=overrides, transport=transport)
    keys = Keys(run.run_id)
    heard = []
    with Bus(run.launcher.service_bus_config()) as watcher:
        watcher.subscribe(keys.everything, lambda key, payload: heard.append((key, payload)))
        with pytest.raises(BusError):
            with Bus(BusConfig(connect=(run.endpoint,), connect_timeout_ms=1500)) as outsider:
                outsider.put(keys.control, codec.encode_control("shutdown"))
                outsider.put(keys.rx("r1"), codec.encode_inbox(Inbox(FORGED_TICK)))
        assert run.wait_finished(timeout_s=120)
    assert run.stop() == 0
    summary = run.summary
    assert summary["state"] == "finished" and not summary["crashed"]
    batch = run_batch(load_scenario(overrides=overrides))
    key = lambda f: (f["tick"], f["robot"])  # noqa: E731
    assert sorted(summary["fixes"], key=key) == sorted((r.to_dict() for r in batch.fixes), key=key)
    # The watcher closed before run.stop() sent the launcher's own shutdown.
    assert (keys.control, codec.encode_control("shutdown")) not in heard
    assert (keys.rx("r1"), codec.encode_inbox(Inbox(FORGED_TICK))) not in heard
    assert_private(run.launcher.log_dir / "security")


def test_insecure_warns_what_it_exposes_and_lets_an_outside_client_in(tmp_path):
    launcher = subprocess.Popen(
        [sys.executable, "-m", "swarm.cli", "launch", "--insecure", "--record", str(tmp_path / "s.rrd"),
         "--set", "agent.fixes=50", "--realtime", "1.0"],  # paced: still running when the client looks
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        first = launcher.stdout.readline()
        assert first.startswith("swarm: run "), first
        run_id, endpoint = first.split()[2], first.split()[4].rstrip(":")
        assert not (Path(first.rsplit("logs in ", 1)[1].strip()) / "security").exists()  # no key material made
        running = []
        with Bus(BusConfig(connect=(endpoint,))) as outsider:  # no credentials at all
            outsider.subscribe(Keys(run_id).status, lambda _k, p: running.append(codec.decode_status(p)["state"]))
            deadline = time.monotonic() + 60
            while "running" not in running:
                assert time.monotonic() < deadline, "the outside client heard no status of the run"
                time.sleep(0.05)
        launcher.send_signal(signal.SIGINT)
        _, err = launcher.communicate(timeout=120)  # a guard against a hang, not a bound on the stop
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.communicate()
    assert launcher.returncode == 130
    assert f"swarm: warning: {INSECURE_WARNING}" in err
