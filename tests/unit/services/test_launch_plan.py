"""The launch plan: which processes a run starts, in which order, where and with which command
line, computed from the scenario, the hosts and the options alone (nothing is started)."""

from __future__ import annotations

import ast
import shlex
from pathlib import Path

import pytest

from services.launcher import plan as plan_module
from services.launcher.hosts import HostConfig, HostsConfig
from services.launcher.plan import (
    LaunchRequest,
    RunSecurity,
    SecurityMode,
    check_launch,
    plan_launch,
    router_names,
    scenario_args,
    security_mode,
)
from swarm.core.scenario import ScenarioError, load_scenario
from swarm.runtime.security import TlsFiles

DEMO = load_scenario()  # beacons A, B, C; agents r1, r2
ROBOTS = ["A", "B", "C", "r1", "r2"]


def option(argv, name: str) -> str:
    """The value after ``name`` in ``argv`` (which must hold it once)."""
    assert list(argv).count(name) == 1, (name, argv)
    return argv[list(argv).index(name) + 1]


def by_name(plan) -> dict:
    return {spec.name: spec for spec in plan.processes}


def test_a_default_run_starts_a_loopback_router_then_the_recorder_the_medium_and_a_forked_process_per_robot():
    plan = plan_launch(DEMO, LaunchRequest("run1", record="/tmp/s.rrd"), port=7000)
    assert plan.endpoint == "tcp/127.0.0.1:7000" and plan.listener == "router"
    assert [s.name for s in plan.routers] == ["router"]
    assert [s.name for s in plan.members] == ["recorder", "medium", *ROBOTS]
    assert option(plan.routers[0].argv, "--listen") == plan.endpoint
    for spec in plan.members:
        assert spec.argv[0] == spec.kind
        assert option(spec.argv, "--run") == "run1" and option(spec.argv, "--connect") == plan.endpoint
        assert option(spec.argv, "--lease-ms") == str(DEMO.lease_ms)
        assert spec.forked == (spec.kind == "robot") and spec.prefix == () and not spec.remote
    specs = by_name(plan)
    assert option(specs["r1"].argv, "--id") == "r1"
    assert option(specs["recorder"].argv, "--output") == "/tmp/s.rrd"
    assert option(specs["recorder"].argv, "--rssi-robot") == "r1"  # the first agent, listened to from tick 0
    assert option(specs["medium"].argv, "--wait-for") == "recorder,launcher"
    assert plan.tokens == {"service/medium", "service/recorder", *(f"robot/{r}" for r in ROBOTS)}
    assert not any("--credentials" in s.argv or "--tls-ca" in s.argv for s in plan.processes)


def test_the_medium_loads_the_launchers_scenario_and_is_paced_and_recorded_as_asked():
    overrides = ("agent.fixes=3", 'faults=[{tick = 5, action = "kill", target = "r2"}]')
    request = LaunchRequest("run1", scenario_args=scenario_args("configs/failover.toml", overrides), realtime=2.0,
                            viewer_url="rerun+http://127.0.0.1:9876/proxy")
    specs = by_name(plan_launch(DEMO, request, port=7000))
    medium = list(specs["medium"].argv)
    assert medium[medium.index("--scenario"):medium.index("--scenario") + 6] == [
        "--scenario", "configs/failover.toml", "--set", overrides[0], "--set", overrides[1]]
    assert option(medium, "--realtime") == "2.0"
    assert option(specs["recorder"].argv, "--connect-viewer") == "rerun+http://127.0.0.1:9876/proxy"
    assert "--scenario" not in scenario_args(None, ())


def test_with_the_embedded_transport_the_medium_is_the_router_and_starts_first():
    plan = plan_launch(DEMO, LaunchRequest("run1", transport="embedded"), port=7000)
    assert [s.name for s in plan.routers] == ["medium"] and plan.listener == "medium"
    assert [s.name for s in plan.members] == ["recorder", *ROBOTS]
    medium = plan.routers[0].argv
    assert option(medium, "--listen") == plan.endpoint and "--connect" not in medium
    assert "service/medium" in plan.tokens  # the router it hosts holds no token, the medium does
    assert router_names(None, LaunchRequest("run1", transport="embedded")) == []


def test_a_run_joining_a_running_router_starts_none_and_connects_everything_there():
    request = LaunchRequest("run1", router="tcp/127.0.0.1:7447")
    plan = plan_launch(DEMO, request)  # no port: nothing of the run listens
    assert plan.routers == () and plan.listener is None and plan.endpoint == "tcp/127.0.0.1:7447"
    assert [s.name for s in plan.members] == ["recorder", "medium", *ROBOTS]
    assert all(option(s.argv, "--connect") == "tcp/127.0.0.1:7447" for s in plan.members)
    assert router_names(None, request) == []


def test_a_run_starting_its_own_router_here_needs_its_port():
    with pytest.raises(ValueError, match="port"):
        plan_launch(DEMO, LaunchRequest("run1"))


def hosts() -> HostsConfig:
    return HostsConfig((
        HostConfig("core", "ip netns exec lab-1", address="10.77.0.1", runs=("services",)),
        HostConfig("field", "ip netns exec lab-2", address="10.77.0.2", runs=("beacons",)),
        HostConfig("far", "ssh far.lab", address="10.77.0.3", runs=("agents",)),
    ), port=7447)


def test_on_hosts_each_host_runs_a_router_linked_to_the_first_and_each_process_joins_its_own_hosts():
    plan = plan_launch(DEMO, LaunchRequest("run1"), hosts=hosts())
    assert plan.endpoint == "tcp/10.77.0.1:7447" and plan.listener == "router-core"
    routers = by_name(plan)
    assert [s.name for s in plan.routers] == ["router-core", "router-field", "router-far"]
    assert "--connect" not in routers["router-core"].argv
    for name, address in (("router-field", "10.77.0.2"), ("router-far", "10.77.0.3")):
        assert option(routers[name].argv, "--listen") == f"tcp/{address}:7447"
        assert option(routers[name].argv, "--connect") == plan.endpoint
    specs = by_name(plan)
    assert specs["medium"].prefix == ("ip", "netns", "exec", "lab-1") and not specs["medium"].forked
    assert option(specs["A"].argv, "--connect") == "tcp/10.77.0.2:7447" and specs["A"].forked  # a namespace: forked
    r1 = specs["r1"]
    assert option(r1.argv, "--connect") == "tcp/10.77.0.3:7447"
    assert r1.prefix == ("ssh", "far.lab") and r1.remote and not r1.forked  # behind ssh: a fresh interpreter
    assert routers["router-far"].remote and not routers["router-core"].remote
    assert router_names(hosts(), LaunchRequest("run1")) == ["router-core", "router-field", "router-far"]


def test_a_command_behind_a_remote_shell_is_one_quoted_string_that_ends_with_its_stdin():
    overrides = ('faults=[{tick = 100000, action = "kill", target = "r2"}]',)
    request = LaunchRequest("run1", scenario_args=scenario_args(None, overrides))
    far = HostsConfig((HostConfig("core", "ip netns exec lab-1", address="10.77.0.1"),
                       HostConfig("far", "ssh far.lab", address="10.77.0.3", runs=("medium",))))
    medium = by_name(plan_launch(DEMO, request, hosts=far))["medium"]
    command = medium.command("/usr/bin/python3")
    assert command[:2] == ["ssh", "far.lab"] and len(command) == 3
    assert shlex.split(command[2]) == ["/usr/bin/python3", "-m", "swarm.cli", "--exit-with-stdin", *medium.argv]
    router = by_name(plan_launch(DEMO, request, hosts=far))["router-core"]
    assert router.command("python") == ["ip", "netns", "exec", "lab-1", "python", "-m", "swarm.cli", *router.argv]


def test_authentication_is_on_everywhere_tls_across_hosts_and_the_scenario_or_insecure_turn_them_off():
    assert security_mode(DEMO, multi_host=False) == SecurityMode(authenticated=True, tls=False, mtls=False)
    on = security_mode(DEMO, multi_host=True)
    assert on.authenticated and on.tls and on.mtls
    tls = security_mode(load_scenario(overrides=["security.tls=true", "security.mtls=false"]), multi_host=False)
    assert tls.tls and not tls.mtls and tls.authenticated
    plain = security_mode(load_scenario(overrides=["security.enabled=false", "security.tls=false"]), multi_host=True)
    assert not (plain.authenticated or plain.tls or plain.mtls)
    assert security_mode(load_scenario(overrides=["security.tls=true"]), multi_host=True, insecure=True) == SecurityMode()


def test_a_secured_run_gives_each_process_its_own_credentials_and_the_routers_what_they_enforce(tmp_path):
    names = [*ROBOTS, "medium", "recorder", "launcher", "router"]
    tls = TlsFiles(*(tmp_path / f for f in ("ca.pem", "router.pem", "router.key", "client.pem", "client.key")))
    security = RunSecurity({n: tmp_path / f"{n}.credentials.json" for n in names}, tmp_path / "router.dictionary",
                           tmp_path / "router.acl.json", tls, mtls=True, router_ids={"router": "1abc"})
    plan = plan_launch(DEMO, LaunchRequest("run1"), security, port=7000)
    assert plan.endpoint == "tls/127.0.0.1:7000"
    router = plan.routers[0].argv
    assert option(router, "--auth-dictionary") == str(tmp_path / "router.dictionary")
    assert option(router, "--acl") == str(tmp_path / "router.acl.json")
    assert option(router, "--tls-certificate") == str(tls.certificate) and option(router, "--tls-key") == str(tls.key)
    assert option(router, "--zid") == "1abc"
    for spec in plan.members:
        assert option(spec.argv, "--credentials") == str(tmp_path / f"{spec.name}.credentials.json")
        assert option(spec.argv, "--tls-ca") == str(tls.ca)
        assert option(spec.argv, "--tls-client-certificate") == str(tls.client_certificate)
        assert "--acl" not in spec.argv and "--tls-key" not in spec.argv  # what only a router holds


def test_a_launch_its_options_cannot_run_is_refused_before_anything_starts():
    joined = LaunchRequest("run1", router="tcp/127.0.0.1:7447", insecure=True)
    check_launch(DEMO, joined)
    check_launch(load_scenario(overrides=["security.enabled=false"]), LaunchRequest("run1", router=joined.router))
    for secured in (DEMO, load_scenario(overrides=["security.enabled=false", "security.tls=true"])):
        with pytest.raises(ScenarioError, match="--insecure"):  # secured by default, or by TLS alone
            check_launch(secured, LaunchRequest("run1", router=joined.router))
    with pytest.raises(ScenarioError, match="faults"):
        check_launch(load_scenario(overrides=['faults=[{tick = 5, action = "kill", target = "router"}]']), joined)
    with pytest.raises(ValueError, match="one host"):
        check_launch(DEMO, LaunchRequest("run1", router="tcp/127.0.0.1:7447", transport="embedded"))
    with pytest.raises(ValueError, match="one router per host"):
        check_launch(DEMO, LaunchRequest("run1", transport="embedded"), hosts())
    with pytest.raises(ValueError, match="transport"):
        check_launch(DEMO, LaunchRequest("run1", transport="carrier-pigeon"))
    with pytest.raises(ScenarioError, match="--hosts"):
        check_launch(load_scenario(overrides=['faults=[{tick = 5, action = "cut", target = "core"}]']),
                     LaunchRequest("run1"))


def test_every_command_line_is_strings_only_as_a_process_or_the_spawners_json_takes_it():
    security = RunSecurity({"medium": Path("/run/s/medium.credentials.json")}, router_ids={"router": "1abc"})
    plan = plan_launch(DEMO, LaunchRequest("run1", realtime=1.5), security, port=7000)
    assert option(by_name(plan)["medium"].argv, "--credentials") == "/run/s/medium.credentials.json"
    assert all(isinstance(arg, str) for spec in plan.processes for arg in spec.argv)


def test_the_plan_starts_nothing_it_imports_no_process_socket_or_bus_module():
    tree = ast.parse(Path(plan_module.__file__).read_text())
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    imported |= {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    impure = {"os", "subprocess", "socket", "signal", "threading", "tempfile", "secrets", "zenoh", "swarm.wire.bus",
              "services.launcher.supervision", "services.launcher.spawner_client"}
    assert imported & impure == set()
