"""Authentication and access control for a run: credentials per process and the router's ACL.

With ``[security] enabled = true`` the launcher makes a fresh user and random password for
every robot and service (never written anywhere but the run's private log folder), gives the
router the password dictionary, and an access-control list generated from the scenario with
``default_permission = "deny"``. A robot may then publish only on its own keys (its report, its
pose, its events and bursts sent as itself on any channel), subscribe only to its own inbox and
the run's control key, and query only its own spec: it cannot pose as a beacon or as another
robot, and cannot publish truth. Services (medium, recorder, launcher) may use the whole run.
A session with a wrong password is refused by the router.
"""

from __future__ import annotations

import json
import os
import secrets
from dataclasses import dataclass
from pathlib import Path

from .keys import Keys

SERVICES = ("medium", "recorder", "launcher")
_ALL_MESSAGES = [
    "put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
    "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
]


@dataclass(frozen=True)
class Credentials:
    """A Zenoh user name and password."""

    user: str
    password: str


def make_credentials(names: list[str]) -> dict[str, Credentials]:
    """A fresh random password for each name (robots and services)."""
    return {name: Credentials(name, secrets.token_urlsafe(24)) for name in names}


def write_private(path: Path, text: str) -> Path:
    """Write ``text`` readable by this user only."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return path


def dictionary_text(credentials: dict[str, Credentials]) -> str:
    """The router's ``user:password`` dictionary."""
    return "".join(f"{c.user}:{c.password}\n" for c in credentials.values())


def _rule(rule_id: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs}


def access_control(keys: Keys, robots: list[str], services: tuple[str, ...] = SERVICES) -> dict:
    """The router's ``access_control`` configuration for a run (module docstring)."""
    rules = [_rule("services", ["ingress", "egress"], _ALL_MESSAGES, [keys.everything])]
    subjects = [{"id": "services", "usernames": list(services)}]
    policies = [{"rules": ["services"], "subjects": ["services"]}]
    for robot in robots:
        own = f"robot-{robot}"
        sends = [keys.report(robot), keys.pose(robot), keys.event(robot), keys.tx("*", robot)]
        rules += [
            # What it sends: only as itself. Its publishers must also hear of the subscribers,
            # declared on wildcards such as report/* (Zenoh filters at the writer once a publisher
            # knows them, and would otherwise drop everything after the first sample).
            _rule(f"{own}-out", ["ingress"], ["put"], sends),
            _rule(f"{own}-out-subscribers", ["egress"], ["declare_subscriber"], [keys.everything]),
            # What it hears: its inbox and the run's control key.
            _rule(f"{own}-in", ["ingress", "egress"], ["declare_subscriber", "put"], [keys.rx(robot), keys.control]),
            _rule(f"{own}-alive", ["ingress"], ["liveliness_token"], [keys.alive("robot", robot)]),
            _rule(f"{own}-medium", ["ingress", "egress"],
                  ["declare_liveliness_subscriber", "liveliness_token", "liveliness_query"],
                  [keys.alive("service", "medium")]),
            _rule(f"{own}-spec", ["ingress", "egress"], ["query", "reply"], [keys.spec(robot)]),
            _rule(f"{own}-introspect", ["ingress", "egress"], ["declare_queryable", "query", "reply"],
                  [keys.introspect(robot)]),
        ]
        subjects.append({"id": own, "usernames": [robot]})
        policies.append({"rules": [r["id"] for r in rules if r["id"].startswith(f"{own}-")], "subjects": [own]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def write_run_security(folder: Path, keys: Keys, robots: list[str]) -> tuple[dict[str, Path], Path, Path]:
    """Credentials files per process, the router's dictionary and its ACL, in ``folder`` (0700)."""
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    credentials = make_credentials([*robots, *SERVICES])
    files = {
        name: write_private(folder / f"{name}.credentials.json", json.dumps({"user": c.user, "password": c.password}))
        for name, c in credentials.items()
    }
    dictionary = write_private(folder / "router.dictionary", dictionary_text(credentials))
    acl = write_private(folder / "router.acl.json", json.dumps(access_control(keys, robots)))
    return files, dictionary, acl


def read_credentials(path: str | Path) -> Credentials:
    """Credentials from a file written by :func:`write_run_security`."""
    data = json.loads(Path(path).read_text())
    return Credentials(str(data["user"]), str(data["password"]))
