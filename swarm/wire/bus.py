"""The message bus: a thin layer over a Zenoh session. The only module that imports zenoh.

Callbacks run on Zenoh's threads; every process here pushes what arrives into one queue and
handles it on its main thread. A Zenoh session with callback subscribers keeps threads alive
that are not daemon threads: the interpreter waits for them at exit and never finishes unless
the session is closed first. So a process must close its :class:`Bus` (``with Bus(...)`` or
``finally``) before it exits.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the swarm's Zenoh network.

    Parameters
    ----------
    connect : tuple of str
        Endpoints to connect to (the router), e.g. ``"tcp/127.0.0.1:7447"``.
    listen : tuple of str
        Endpoints to listen on (routers).
    mode : {"client", "router", "peer"}
        Zenoh mode; every process but the router is a client of it.
    connect_timeout_ms : int
        How long opening waits for the router before it fails.
    lease_ms : int or None
        Liveliness lease of this session: how soon others notice it hung (not exited).
    user, password : str or None
        Zenoh user/password authentication of this session.
    auth_dictionary : str or None
        A router's ``user:password`` file: sessions without a matching pair are refused.
    access_control : str or None
        A router's ``access_control`` configuration, as JSON (see :mod:`swarm.runtime.security`).
    tls_ca, tls_certificate, tls_key : str or None
        PEM files for ``tls/`` endpoints: the CA that signed the routers' certificate (to verify
        it), and a listening router's own certificate and key.
    tls_client_certificate, tls_client_key : str or None
        Mutual TLS: the certificate this session presents (a router then also requires one from
        every client).
    """

    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ()
    mode: str = "client"
    connect_timeout_ms: int = 10_000
    lease_ms: int | None = None
    user: str | None = None
    password: str | None = None
    auth_dictionary: str | None = None
    access_control: str | None = None
    tls_ca: str | None = None
    tls_certificate: str | None = None
    tls_key: str | None = None
    tls_client_certificate: str | None = None
    tls_client_key: str | None = None
    extra: tuple[tuple[str, str], ...] = field(default=())

    def zenoh_config(self) -> zenoh.Config:
        """The Zenoh configuration: no multicast scouting, so runs only meet through routers;
        no shared memory."""
        config = zenoh.Config()
        config.insert_json5("mode", json.dumps(self.mode))
        config.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.listen:
            config.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        config.insert_json5("scouting/multicast/enabled", "false")
        # Zenoh maps a 16 MiB shared-memory pool into every process that sends large samples
        # (inbox batches) on one host; a lockstep swarm gains nothing from it.
        config.insert_json5("transport/shared_memory/enabled", "false")
        if self.mode == "client":
            config.insert_json5("connect/timeout_ms", str(self.connect_timeout_ms))
            config.insert_json5("connect/exit_on_failure", "true")
        if self.lease_ms is not None:
            config.insert_json5("transport/link/tx/lease", str(self.lease_ms))
            config.insert_json5("transport/link/tx/keep_alive", "4")
        if self.user is not None:
            config.insert_json5("transport/auth/usrpwd/user", json.dumps(self.user))
            config.insert_json5("transport/auth/usrpwd/password", json.dumps(self.password or ""))
        if self.auth_dictionary is not None:
            config.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(self.auth_dictionary))
        if self.access_control is not None:
            config.insert_json5("access_control", self.access_control)
        if self.tls_ca is not None:
            config.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(self.tls_ca))
        if self.tls_certificate is not None:
            config.insert_json5("transport/link/tls/listen_certificate", json.dumps(self.tls_certificate))
            config.insert_json5("transport/link/tls/listen_private_key", json.dumps(self.tls_key))
        if self.tls_client_certificate is not None:
            config.insert_json5("transport/link/tls/enable_mtls", "true")
            config.insert_json5("transport/link/tls/connect_certificate", json.dumps(self.tls_client_certificate))
            config.insert_json5("transport/link/tls/connect_private_key", json.dumps(self.tls_client_key))
        for key, value in self.extra:
            config.insert_json5(key, value)
        return config


class BusError(RuntimeError):
    """The bus could not be opened (no router at the endpoint, bad configuration)."""


def open_bus(config: "BusConfig", log) -> "Bus | None":
    """A Bus, or None after logging why it could not be opened (the caller exits with a code)."""
    try:
        return Bus(config)
    except BusError as exc:
        log.error("%s", exc)
        return None


class Bus:
    """One process's Zenoh session with the few operations the swarm uses.

    Handlers receive ``(key: str, payload: bytes)``. ``subscriptions`` lists every key
    expression this process subscribes to or queries, for introspection.
    """

    def __init__(self, config: BusConfig) -> None:
        try:
            self._session = zenoh.open(config.zenoh_config())
        except zenoh.ZError as exc:
            raise BusError(f"cannot open a Zenoh session ({config.mode}, connect {list(config.connect)}): {exc}") from None
        self._entities: list = []
        self._publishers: dict[str, zenoh.Publisher] = {}
        self.subscriptions: list[str] = []
        #: Whether this session is a router others connect to.
        self.hosts_router = config.mode == "router"

    def __enter__(self) -> "Bus":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        if self._session is None:
            return
        session, self._session = self._session, None
        try:
            session.close()
        except zenoh.ZError:
            pass  # already closed by a lost router: nothing left to release

    @property
    def closed(self) -> bool:
        return self._session is None

    def put(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on ``key`` (a declared publisher per key, reused)."""
        publisher = self._publishers.get(key)
        if publisher is None:
            publisher = self._session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            self._publishers[key] = publisher
        publisher.put(payload)

    def subscribe(self, key: str, handler: Callable[[str, bytes], None]) -> None:
        """Call ``handler(key, payload)`` for every sample on ``key`` (may be a wildcard)."""

        def on_sample(sample: zenoh.Sample) -> None:
            handler(str(sample.key_expr), sample.payload.to_bytes())

        self._entities.append(self._session.declare_subscriber(key, on_sample))
        self.subscriptions.append(key)

    def watch_liveliness(self, key: str, handler: Callable[[str, bool], None], history: bool = True) -> None:
        """Call ``handler(key, alive)`` when a liveliness token on ``key`` appears or goes."""

        def on_sample(sample: zenoh.Sample) -> None:
            handler(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        self._entities.append(self._session.liveliness().declare_subscriber(key, on_sample, history=history))
        self.subscriptions.append(f"liveliness:{key}")

    def declare_token(self, key: str) -> None:
        """Hold a liveliness token on ``key`` for as long as this session lives."""
        self._entities.append(self._session.liveliness().declare_token(key))

    def serve(self, key: str, handler: Callable[[str], bytes | None]) -> None:
        """Answer queries on ``key``: ``handler(concrete_key)`` returns the reply or None.

        Replies carry the concrete key, never the query's (wildcards collapse otherwise).
        """

        def on_query(query: zenoh.Query) -> None:
            concrete = str(query.key_expr)
            reply = handler(concrete)
            if reply is not None:
                query.reply(concrete, reply)

        self._entities.append(self._session.declare_queryable(key, on_query))

    def query(self, key: str, timeout_s: float = 5.0) -> list[tuple[str, bytes]]:
        """Ask every queryable on ``key``; returns ``(key, payload)`` of the good replies."""
        replies = []
        for reply in self._session.get(key, timeout=timeout_s):
            if reply.ok is not None:
                replies.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes()))
        return replies


def intersects(a: str, b: str) -> bool:
    """Whether two key expressions can match a common key."""
    return zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b))


def run_router(config: BusConfig, stop: Callable[[float], bool]) -> None:
    """Run a Zenoh router (``config.mode == "router"``) until ``stop(timeout)`` returns True."""
    session = zenoh.open(config.zenoh_config())
    try:
        while not stop(0.5):
            pass
    finally:
        session.close()
