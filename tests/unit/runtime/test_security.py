"""The generated ACL (swarm.runtime.security): what each robot may send and hear, flow by flow.

Flows are the router's: ``ingress`` is what a robot sends into it, ``egress`` what it sends on to
the robot. A message a robot only receives must never be allowed ``ingress`` from it.
"""

import os

import pytest

from swarm.wire.keys import Keys
from swarm.runtime.security import SERVICES, access_control, private_folder, write_run_security

KEYS = Keys("run1")
ROBOTS = ["A", "r1"]
#: What a robot sends (writes, declares, answers) reaches others through the router's ingress.
SENDING = {"put", "delete", "declare_queryable", "reply", "liveliness_token"}
#: What a robot receives leaves the router on egress.
RECEIVING = {"put", "delete", "reply", "query", "liveliness_token"}


def robot_grants(robot: str, flow: str, messages: set[str]) -> set[tuple[str, str]]:
    """``(message, key_expr)`` pairs the ACL lets through for ``robot`` on ``flow``."""
    acl = access_control(KEYS, ROBOTS)
    subject = next(s["id"] for s in acl["subjects"] if s.get("usernames") == [robot])
    rule_ids = {r for p in acl["policies"] if subject in p["subjects"] for r in p["rules"]}
    granted = set()
    for rule in acl["rules"]:
        if rule["id"] in rule_ids and flow in rule["flows"]:
            assert rule["permission"] == "allow"
            granted |= {(m, k) for m in rule["messages"] if m in messages for k in rule["key_exprs"]}
    return granted


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_robot_sends_only_on_its_own_keys(robot):
    own = {KEYS.reply(robot), KEYS.pose(robot), KEYS.event(robot), KEYS.tx("*", robot)}
    assert robot_grants(robot, "ingress", SENDING) == {
        *(("put", k) for k in own),
        ("liveliness_token", KEYS.alive("robot", robot)),
        ("declare_queryable", KEYS.introspect(robot)),
        ("reply", KEYS.introspect(robot)),
    }


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_robot_cannot_put_on_control_or_on_its_inbox_but_hears_both(robot):
    sent = robot_grants(robot, "ingress", {"put", "delete"})
    assert ("put", KEYS.control) not in sent and ("put", KEYS.rx(robot)) not in sent
    heard = robot_grants(robot, "egress", RECEIVING)
    assert {("put", KEYS.control), ("put", KEYS.rx(robot))} <= heard
    assert robot_grants(robot, "ingress", {"declare_subscriber"}) == {
        ("declare_subscriber", KEYS.control), ("declare_subscriber", KEYS.rx(robot))}


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_robot_watches_the_medium_and_asks_for_its_spec_without_posing_as_either(robot):
    medium = KEYS.alive("service", "medium")
    assert robot_grants(robot, "ingress", {"declare_liveliness_subscriber", "liveliness_query", "query"}) == {
        ("declare_liveliness_subscriber", medium), ("liveliness_query", medium), ("query", KEYS.spec(robot))}
    assert robot_grants(robot, "egress", RECEIVING) == {
        ("put", KEYS.control), ("put", KEYS.rx(robot)), ("liveliness_token", medium),
        ("reply", KEYS.spec(robot)), ("query", KEYS.introspect(robot))}


def test_services_and_routers_keep_the_whole_run():
    acl = access_control(KEYS, ROBOTS, routers={"router": "1abc"})
    services = next(r for r in acl["rules"] if r["id"] == "services")
    assert services["key_exprs"] == [KEYS.everything] and set(services["flows"]) == {"ingress", "egress"}
    assert next(s for s in acl["subjects"] if s["id"] == "services")["usernames"] == [*SERVICES, "router"]
    assert acl["default_permission"] == "deny"


@pytest.mark.parametrize("robot", ["medium", "launcher", "router", "router-core", "spawner-0"])
def test_no_credentials_for_a_robot_named_like_a_process_of_the_run(tmp_path, robot):
    with pytest.raises(ValueError, match=robot):
        write_run_security(tmp_path / "security", KEYS, ["r1", robot], {"router": "1abc"})
    assert not (tmp_path / "security").exists()


def test_a_robot_gets_no_rule_of_a_robot_whose_id_starts_with_its_own():
    acl = access_control(KEYS, ["r1-x", "r1"])  # r1-x first: its rules are there when r1 comes
    policy = next(p for p in acl["policies"] if p["subjects"] == ["robot-r1"])
    assert policy["rules"] and not [r for r in policy["rules"] if r.startswith("robot-r1-x-")]
    granted = {k for r in acl["rules"] if r["id"] in policy["rules"] for k in r["key_exprs"]}
    assert KEYS.reply("r1-x") not in granted and KEYS.reply("r1") in granted


def test_key_material_goes_only_into_a_folder_of_this_users_own_open_to_nobody_else(tmp_path):
    folder = tmp_path / "security"
    folder.mkdir(mode=0o755)
    (folder / "r1.credentials.json").write_text("left open by someone")
    (folder / "r1.credentials.json").chmod(0o644)
    files, dictionary, acl = write_run_security(folder, KEYS, ROBOTS)
    for path in [folder, *files.values(), dictionary, acl]:
        assert path.stat().st_mode & 0o077 == 0, path  # an open folder or file is narrowed, not reused as it was
    if os.geteuid() == 0:  # only root can hand a folder to another user
        foreign = tmp_path / "foreign"
        foreign.mkdir()
        os.chown(foreign, 65534, -1)
        with pytest.raises(PermissionError, match="own"):
            private_folder(foreign)
