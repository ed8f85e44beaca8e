"""Authentication and access control for a run: credentials per process and the router's ACL.

With security on (every run's default; ``[security] enabled = false`` or ``swarm launch
--insecure`` turn it off) the launcher makes a fresh user and random password for every robot
and service (never written anywhere but the run's private folder, see :func:`private_folder`),
gives the router the password dictionary, and an access-control list generated from the
scenario with ``default_permission = "deny"``: a session without a user and password of the
run cannot even connect. A robot may then publish only on its own keys (its reply, its
pose, its events and bursts sent as itself on any channel), subscribe only to its own inbox and
the run's control key (hearing them, never putting there), watch the medium's liveliness and
query only its own spec: it cannot pose as a beacon, another robot or the medium, and cannot
publish truth or stop the run. Robot ids never name one of the run's own processes
(:func:`swarm.core.scenario.reserved_name`). Services (medium, recorder, launcher) may use the whole run.
A session with a wrong password is refused by the router. With ``tls``, the launcher also makes
a certificate authority for the run and every link becomes ``tls/...`` (clients verify the
routers' certificate against it).
"""

from __future__ import annotations

import ipaddress
import json
import os
import secrets
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from swarm.core.scenario import reserved_name
from swarm.wire.keys import Keys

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


def private_folder(folder: Path) -> Path:
    """``folder``, made if missing, owned by this user and open to nobody else (mode 0700), or
    PermissionError: key material goes only into such a folder. An existing folder is narrowed
    to 0700 (``mkdir`` leaves one it did not make as it was)."""
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    if folder.is_symlink() or folder.stat().st_uid != os.getuid():
        raise PermissionError(f"{folder} is not a folder of this user's own: no key material goes there")
    folder.chmod(0o700)
    return folder


def write_private(path: Path, text: str) -> Path:
    """Write ``text`` readable by this user only (a file already there is narrowed to 0600 first)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
    os.fchmod(fd, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return path


def dictionary_text(credentials: dict[str, Credentials]) -> str:
    """The router's ``user:password`` dictionary."""
    return "".join(f"{c.user}:{c.password}\n" for c in credentials.values())


def _rule(rule_id: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs}


def access_control(
    keys: Keys, robots: list[str], services: tuple[str, ...] = SERVICES, routers: dict[str, str] | None = None
) -> dict:
    """The router's ``access_control`` configuration for a run (module docstring).

    ``routers`` (name -> Zenoh id) are the run's routers: trusted like services, whether they
    are seen by their user name (the router that linked in) or by their id (the one linked to,
    which presents no password)."""
    routers = routers or {}
    rules = [_rule("services", ["ingress", "egress"], _ALL_MESSAGES, [keys.everything])]
    subjects = [{"id": "services", "usernames": [*services, *routers]}]
    policies = [{"rules": ["services"], "subjects": ["services"]}]
    if routers:
        subjects.append({"id": "routers", "zids": sorted(routers.values())})
        policies.append({"rules": ["services"], "subjects": ["routers"]})
    for robot in robots:
        own = f"robot-{robot}"
        sends = [keys.reply(robot), keys.pose(robot), keys.event(robot), keys.tx("*", robot)]
        mine = [
            # What it sends: only as itself. Its publishers must also hear of the subscribers,
            # declared on wildcards such as reply/* (Zenoh filters at the writer once a publisher
            # knows them, and would otherwise drop everything after the first sample).
            _rule(f"{own}-out", ["ingress"], ["put"], sends),
            _rule(f"{own}-out-subscribers", ["egress"], ["declare_subscriber"], [keys.everything]),
            # What it hears: its inbox and the run's control key. It may subscribe there and be
            # sent what is put there, but not put there itself (a robot must not stop the run).
            _rule(f"{own}-in-subscribers", ["ingress"], ["declare_subscriber"], [keys.rx(robot), keys.control]),
            _rule(f"{own}-in", ["egress"], ["put"], [keys.rx(robot), keys.control]),
            _rule(f"{own}-alive", ["ingress"], ["liveliness_token"], [keys.alive("robot", robot)]),
            # It watches the medium's token, but cannot hold one as the medium.
            _rule(f"{own}-medium-watch", ["ingress"], ["declare_liveliness_subscriber", "liveliness_query"],
                  [keys.alive("service", "medium")]),
            _rule(f"{own}-medium", ["egress"], ["liveliness_token"], [keys.alive("service", "medium")]),
            # It asks for its spec and hears the answer; it cannot answer for it.
            _rule(f"{own}-spec", ["ingress"], ["query"], [keys.spec(robot)]),
            _rule(f"{own}-spec-replies", ["egress"], ["reply"], [keys.spec(robot)]),
            # It answers introspection queries on its own name.
            _rule(f"{own}-introspect", ["ingress"], ["declare_queryable", "reply"], [keys.introspect(robot)]),
            _rule(f"{own}-introspect-queries", ["egress"], ["query"], [keys.introspect(robot)]),
        ]
        rules += mine
        subjects.append({"id": own, "usernames": [robot]})
        # Its own rules only (a prefix match would also give robot r1 the rules of robot r1-x).
        policies.append({"rules": [r["id"] for r in mine], "subjects": [own]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def write_run_security(
    folder: Path, keys: Keys, robots: list[str], routers: dict[str, str] | None = None
) -> tuple[dict[str, Path], Path, Path]:
    """Credentials files per process (robots, services, ``routers`` by name), the routers'
    dictionary and their ACL, in ``folder`` (0700)."""
    # A robot named like a service would share its credentials and ACL subject (the scenario
    # check refuses such ids already; this keeps a hand-made robot list from doing it).
    clashes = sorted({r for r in robots if reserved_name(r)} | (set(robots) & {*SERVICES, *(routers or {})}))
    if clashes:
        raise ValueError(f"robot ids {clashes} are names of the run's own processes")
    private_folder(folder)
    credentials = make_credentials([*robots, *SERVICES, *(routers or {})])
    files = {
        name: write_private(folder / f"{name}.credentials.json", json.dumps({"user": c.user, "password": c.password}))
        for name, c in credentials.items()
    }
    dictionary = write_private(folder / "router.dictionary", dictionary_text(credentials))
    acl = write_private(folder / "router.acl.json", json.dumps(access_control(keys, robots, routers=routers)))
    return files, dictionary, acl


@dataclass(frozen=True)
class TlsFiles:
    """A run's certificate authority, the routers' certificate and key, and the certificate and
    key its clients present for mutual TLS (PEM files)."""

    ca: Path
    certificate: Path
    key: Path
    client_certificate: Path
    client_key: Path


def make_tls(folder: Path, addresses: list[str], days: int = 2) -> TlsFiles:
    """A fresh CA and a router certificate valid for ``addresses`` (and localhost), made with
    the ``openssl`` command in ``folder`` (0700). Key material never leaves that folder."""
    if shutil.which("openssl") is None:
        raise RuntimeError("TLS needs the openssl command (Debian: apt-get install openssl)")
    private_folder(folder)
    ca, ca_key = folder / "ca.pem", folder / "ca.key"
    cert, key, csr = folder / "router.pem", folder / "router.key", folder / "router.csr"
    names = sorted({"127.0.0.1", *addresses})
    san = ",".join(["DNS:localhost"] + [f"IP:{a}" if _is_ip(a) else f"DNS:{a}" for a in names])
    extensions = folder / "router.ext"
    extensions.write_text(f"subjectAltName={san}\n")
    client_cert, client_key, client_csr = folder / "client.pem", folder / "client.key", folder / "client.csr"
    client_extensions = folder / "client.ext"  # a v3 certificate: rustls refuses v1 client certificates
    client_extensions.write_text("extendedKeyUsage=clientAuth\nsubjectAltName=DNS:rssi-swarm-client\n")
    steps = [
        ["req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", ca_key, "-out", ca, "-days", str(days),
         "-subj", "/CN=rssi-swarm run CA"],
        ["req", "-newkey", "rsa:2048", "-nodes", "-keyout", key, "-out", csr, "-subj", "/CN=rssi-swarm router"],
        ["x509", "-req", "-in", csr, "-CA", ca, "-CAkey", ca_key, "-CAcreateserial", "-out", cert,
         "-days", str(days), "-extfile", extensions],
        ["req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", client_key,
         "-out", client_csr, "-subj", "/CN=rssi-swarm client"],
        ["x509", "-req", "-in", client_csr, "-CA", ca, "-CAkey", ca_key, "-CAcreateserial", "-out", client_cert,
         "-days", str(days), "-extfile", client_extensions],
    ]
    for args in steps:
        done = subprocess.run(["openssl", *map(str, args)], capture_output=True, text=True, timeout=60)
        if done.returncode != 0:
            raise RuntimeError(f"openssl {args[0]} failed: {done.stderr.strip()[-300:]}")
    for path in folder.iterdir():
        path.chmod(0o600)
    return TlsFiles(ca, cert, key, client_cert, client_key)


def _is_ip(text: str) -> bool:
    try:
        ipaddress.ip_address(text)
        return True
    except ValueError:
        return False


def read_credentials(path: str | Path) -> Credentials:
    """Credentials from a file written by :func:`write_run_security`."""
    data = json.loads(Path(path).read_text())
    return Credentials(str(data["user"]), str(data["password"]))
