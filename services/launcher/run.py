"""One run of a scenario as real processes: the :class:`Launcher`.

Before anything starts, the launcher claims the run's output paths
(:mod:`services.launcher.outputs`): a path another live run is writing is refused.

Starting (:meth:`Launcher.start`): the launcher makes the run's security files (every run but an
``--insecure`` one), plans its processes (:mod:`services.launcher.plan`), starts the routers, waits until
the one it joins accepts connections, joins the run itself (to follow progress and build the
summary), starts the recorder, the medium and the robots, and waits on liveliness tokens until
all are up. The medium starts ticking once every robot, the recorder and the launcher hold
their tokens.

Following (:meth:`Launcher.poll`, :meth:`Launcher.wait_finished`): the medium's status and
events, the truth (each tick of it plays the faults due, :mod:`services.launcher.faults`) and the
fixes the medium scored (``fix/<robot>``); processes that die are noted as crashed
(:mod:`services.launcher.supervision`).

The end of the run is a handshake, not a timeout (:mod:`swarm.wire.protocol`): the medium's
final status says how many scored fixes it published per robot, after publishing them and its
closing event on the same session. The launcher waits until it holds all of them and the closing
event, or until the medium's token is gone, and acknowledges (``ack/launcher``).

Stopping (:meth:`Launcher.stop`): then the launcher sends ``shutdown`` and stops everyone in order: robots and medium, then the
recorder, which finalizes the .rrd, then the router (or the medium hosting it), escalating to
SIGTERM and SIGKILL after grace periods; then it puts the recording in place if the recorder
could not.
"""

from __future__ import annotations

import logging
import secrets
import tempfile
import time
from pathlib import Path

from services.launcher.faults import FaultInjector
from services.launcher.hosts import load_hosts
from services.launcher.outputs import RunOutputs
from services.launcher.plan import (
    INSECURE_WARNING,
    LaunchPlan,
    LaunchRequest,
    RunSecurity,
    check_launch,
    plan_launch,
    router_names,
    scenario_args,
    security_mode,
)
from services.launcher.summary import Progress, fixes_expected, rejection_totals, run_exit_code, run_summary
from services.launcher.supervision import Child, Supervisor, free_port, wait_listening
from swarm.core.evaluate import FixRecord, ScoredFixes
from swarm.core.messages import END_STATES
from swarm.core.scenario import Scenario, load_scenario
from swarm.runtime.outputs import partial_path
from swarm.runtime.process import Mailbox, Rejections, writable_output
from swarm.runtime.security import make_tls, private_folder, read_credentials, write_run_security
from swarm.wire import codec
from swarm.wire.bus import Bus, BusConfig
from swarm.wire.keys import KeyExprError, Keys

#: Wait at most this long after the end for fixes the medium counted to reach the launcher.


class Launcher:
    """One multi-process run of a scenario. Use :meth:`start`, then :meth:`wait_finished`,
    then :meth:`stop` (always, e.g. in ``finally``); :func:`swarm.testing.launched` does so.

    ``router``: the endpoint of a router already running, which the run joins instead of
    starting its own (``swarm launch --router``); runs sharing it are kept apart by their keys,
    and must be ``insecure``: no authentication, access control or TLS (:data:`INSECURE_WARNING`)."""

    def __init__(
        self,
        scenario: str | Path | None = None,
        overrides: tuple[str, ...] = (),
        record: str | Path = "session.rrd",
        summary: str | Path | None = None,
        run_id: str | None = None,
        realtime: float | None = None,
        log_dir: str | Path | None = None,
        viewer_url: str | None = None,
        transport: str = "router",
        hosts: str | Path | None = None,
        router: str | None = None,
        insecure: bool = False,
    ) -> None:
        self.hosts = None if hosts is None else load_hosts(hosts)  # raises ScenarioError
        self.scenario_arg = None if scenario is None else str(scenario)
        self.overrides = tuple(overrides)
        self.scenario: Scenario = load_scenario(self.scenario_arg, self.overrides)  # raises ScenarioError
        self.record = writable_output(record, "--record")
        self.summary_path = None if summary is None else writable_output(summary, "--summary")
        self.run_id = run_id or secrets.token_hex(4)
        self.request = LaunchRequest(self.run_id, str(self.record), str(partial_path(self.record, self.run_id)),
                                     scenario_args(self.scenario_arg, self.overrides), transport, realtime, viewer_url,
                                     router, insecure)
        check_launch(self.scenario, self.request, self.hosts, str(hosts))  # raises ValueError, ScenarioError
        self.mode = security_mode(self.scenario, multi_host=self.hosts is not None, insecure=insecure)
        self.transport = transport
        self.keys = Keys(self.run_id)
        self.log_dir = Path(log_dir) if log_dir else Path(tempfile.mkdtemp(prefix=f"swarm-{self.run_id}-"))
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.endpoint = ""  # where the launcher joins the run, once started
        self.plan: LaunchPlan | None = None
        self.security = RunSecurity()
        self.supervisor = Supervisor(self.log_dir)
        self.faults = FaultInjector(self.scenario.faults, self.supervisor, self.hosts)
        self.bus: Bus | None = None
        self.mailbox = Mailbox()
        #: The scored fixes the medium published, once each.
        self.scorer = ScoredFixes()
        #: Input the launcher itself refused (a run's processes publish to it; so may a hostile one).
        self.rejections = Rejections(logging.getLogger("swarm.launcher"))
        self.progress = Progress()
        self.alive: set[str] = set()  # liveliness tokens held: "robot/r1", "service/medium", ...
        self.wall_start = time.monotonic()
        self.wall_end: float | None = None
        self.agents = [r.id for r in self.scenario.robots if r.role == "agent"]
        # Last: nothing after it can fail, so a refused launch holds no path (raises OutputInUseError).
        self.outputs = RunOutputs(self.record, self.summary_path, self.run_id)

    @property
    def insecure_warning(self) -> str | None:
        """What the run exposes when it runs without authentication (None: it authenticates)."""
        return None if self.mode.authenticated else INSECURE_WARNING

    @property
    def children(self) -> dict[str, Child]:
        """The processes started, by name (a robot id, ``medium``, ``recorder``, ``router``...)."""
        return self.supervisor.children

    @property
    def crashed(self) -> list[dict]:
        return self.supervisor.crashed

    @property
    def restarted(self) -> list[dict]:
        return self.faults.restarted

    # -- starting -----------------------------------------------------------------------------

    def start(self, timeout_s: float = 60.0, announce=None) -> None:
        """Start every process and return once all of them are up (liveliness).

        ``announce()`` is called once the router's endpoint is known."""
        self.plan = self._plan()
        self.endpoint = self.plan.endpoint
        for spec in self.plan.routers:
            self.supervisor.start(spec)
        if announce:
            announce()
        # The process that listens on the endpoint the launcher joins: one that exits instead (a
        # port it cannot bind, a bad TLS or ACL file) is named at once, not after the Bus's
        # connect timeout.
        if self.plan.listener is not None:
            wait_listening(self.children[self.plan.listener], self.endpoint, timeout_s)
        self._join(timeout_s)
        for spec in self.plan.members:
            self.supervisor.start(spec)
        self._wait_up(timeout_s)

    def _plan(self) -> LaunchPlan:
        """Make the run's security files (as far as it is secured) and plan its processes."""
        mode = self.mode
        # Zenoh ids name the routers in the ACL; Zenoh refuses ids with a leading 0.
        ids = {name: f"{secrets.randbits(60) | 1 << 60:x}" for name in router_names(self.hosts, self.request)}
        folder = self.log_dir / "security"
        credentials, dictionary, acl, tls = {}, None, None, None
        if mode.authenticated or mode.tls:
            private_folder(folder)
        if mode.authenticated:
            robots = [r.id for r in self.scenario.robots]
            credentials, dictionary, acl = write_run_security(folder, self.keys, robots, ids)
        if mode.tls:
            tls = make_tls(folder / "tls", [h.address for h in self.hosts.hosts] if self.hosts else ["127.0.0.1"])
        self.security = RunSecurity(credentials, dictionary, acl, tls, mode.mtls, ids)
        port = free_port() if self.hosts is None and self.request.router is None else None
        return plan_launch(self.scenario, self.request, self.security, self.hosts, port)

    def service_bus_config(self, connect_timeout_s: float = 10.0) -> BusConfig:
        """A session that joins the started run as the launcher, one of its services: the
        launcher's credentials and the run's TLS, as far as the run has them."""
        security, tls = self.security, self.security.tls
        login = read_credentials(security.credentials["launcher"]) if "launcher" in security.credentials else None
        return BusConfig(
            connect=(self.endpoint,), connect_timeout_ms=int(connect_timeout_s * 1000),
            user=login and login.user, password=login and login.password,
            tls_ca=str(tls.ca) if tls else None,
            tls_client_certificate=str(tls.client_certificate) if security.mtls else None,
            tls_client_key=str(tls.client_key) if security.mtls else None,
        )

    def _join(self, timeout_s: float) -> None:
        """Open the launcher's own session, follow the run's keys and hold the launcher's token."""
        self.bus = Bus(self.service_bus_config(timeout_s))
        post = self.mailbox.post
        self.bus.subscribe(self.keys.truth, lambda k, p: post("truth", k, p))
        self.bus.subscribe(self.keys.fix("*"), lambda k, p: post("fix", k, p))
        self.bus.subscribe(self.keys.status, lambda k, p: post("status", k, p))
        self.bus.subscribe(self.keys.event("*"), lambda k, p: post("event", k, p))
        self.bus.watch_liveliness(self.keys.alive("*", "*"), lambda k, alive: post("alive", k, alive))
        self.bus.declare_token(self.keys.alive("service", "launcher"))

    def _wait_up(self, timeout_s: float) -> None:
        """Return once every process holds its liveliness token; raise if one exits first."""
        wanted = self.plan.tokens
        deadline = time.monotonic() + timeout_s
        while not wanted <= self.alive:
            if time.monotonic() > deadline:
                raise TimeoutError(f"not up within {timeout_s:.0f} s: {sorted(wanted - self.alive)}")
            self.poll(0.2)
            dead = [c for c in self.children.values() if c.exit_code is not None]
            if dead:
                raise RuntimeError(f"{dead[0].name} exited with code {dead[0].exit_code} while starting:\n{dead[0].log_tail()}")

    # -- following the run -------------------------------------------------------------------

    def poll(self, timeout_s: float = 0.0) -> None:
        """Handle what arrived (waiting up to ``timeout_s`` for the first item) and check children."""
        item = self.mailbox.take(timeout_s) if timeout_s > 0 else None
        for item in ([item] if item else []) + self.mailbox.drain():
            self._handle(item)
        self.supervisor.check()

    def _handle(self, item: tuple) -> None:
        """Act on one message: ``(kind, key, payload)``, or ``("alive", key, up)``. Bad input
        is counted in :attr:`rejections`, never raised: it must not take the run's driver down."""
        kind, key = item[0], item[1]
        try:
            if kind == "truth":
                tick = codec.decode_truth(item[2])[0]
                self.progress.events += self.faults.at_tick(tick)
            elif kind == "fix":
                record = codec.decode_fix_record(item[2])
                self.keys.sender(key, record.robot)  # the record of robot r travels on fix/r
                self.scorer.add(record)
            elif kind == "status":
                self.progress.update(codec.decode_status(item[2]))
                if self.finished:  # each final status is answered: with what is in, short or not
                    self._acknowledge()
            elif kind == "event":
                event = codec.decode_event(item[2])
                source = self.keys.parse(key)[1]
                if source != "medium" and event["robot"] != source:  # the medium reports on robots
                    self.rejections.reject("mismatch", f"event on {key} claims to be from {event['robot']!r}")
                    return
                self.progress.add_event(source, event)
            elif kind == "alive":
                _, who, name = self.keys.parse(key)
                (self.alive.add if item[2] else self.alive.discard)(f"{who}/{name}")
        except codec.CodecError as exc:
            self.rejections.reject(exc.reason, f"{kind} on {key}: {exc}")
        except KeyExprError as exc:
            self.rejections.reject(exc.reason, str(exc))
        except Exception as exc:  # well formed yet impossible (say a fix of a tick never simulated)
            self.rejections.reject("field", f"{kind} on {key}: {type(exc).__name__}: {exc}")

    @property
    def records(self) -> list[FixRecord]:
        """Scored fixes so far, in arrival order."""
        return self.scorer.records

    @property
    def fixes_expected(self) -> int | None:
        return fixes_expected(self.scenario)

    @property
    def finished(self) -> bool:
        return self.progress.state in END_STATES

    def infrastructure_failure(self) -> dict | None:
        """The first crashed router, medium or spawner (its robots die with it), which ends any run."""
        return next((c for c in self.crashed if c["kind"] in ("router", "medium", "spawner")), None)

    def wait_finished(self, timeout_s: float | None = None, on_progress=None) -> bool:
        """Follow the run until the medium announces its end; False on timeout or a dead
        router/medium. ``on_progress(launcher)`` is called as status arrives."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self.finished:
            if self.infrastructure_failure() or (deadline and time.monotonic() > deadline):
                return False
            self.poll(0.25)
            if on_progress:
                on_progress(self)
        self._acknowledge_the_end()
        return True

    def _acknowledge_the_end(self) -> None:
        """Take every scored fix the final status announces (:mod:`swarm.wire.protocol`). The
        medium published them before its final status, on one session; what a router restart
        lost on the way it sends again when an acknowledgement (:meth:`_acknowledge`, sent for
        every final status) falls short. Only the medium's death (its token gone) ends the wait
        early. The closing event (the medium's timing) comes just before the final status."""
        while not self.scorer.complete(self.progress.scored):
            if "service/medium" not in self.alive or self.infrastructure_failure():
                return
            self.poll(0.1)
        self._acknowledge()

    def _acknowledge(self) -> None:
        """Tell the medium which scored fixes the launcher holds (``ack/launcher``), while the
        launcher's session is open (a final status may still be in the mailbox after it closed)."""
        if self.bus is None or self.bus.closed:
            return
        self.bus.put(self.keys.ack("launcher"), codec.encode_ack("launcher", dict(self.scorer.counts)))

    def signal(self, name: str, signum: int) -> None:
        """Send ``signum`` to process ``name`` (a robot id, ``medium``, ``recorder``, ``router``)."""
        self.supervisor.signal(name, signum)

    # -- stopping -----------------------------------------------------------------------------

    def stop(self) -> int:
        """Stop every process in order; returns the launcher's exit code (idempotent)."""
        if self.wall_end is None:
            self.wall_end = time.monotonic()
        self.poll(0.0)  # record any crash that happened before the stop
        self.supervisor.stopping_all()
        if self.bus is not None and not self.bus.closed:
            try:
                self.bus.put(self.keys.control, codec.encode_control("shutdown"))
            except Exception:  # the router may be the thing that died
                pass
        router_kind = "router" if self.transport == "router" else "medium"  # whoever hosts the router
        self.supervisor.stop_members(router_kind, cut_off=self.infrastructure_failure() is not None)
        if self.bus is not None:
            self.poll(0.0)
            self.bus.close()
        self.supervisor.stop_routers(router_kind)
        self.poll(0.0)
        self.outputs.place_recording()
        return run_exit_code(self.progress.state, self.crashed)

    # -- reporting ----------------------------------------------------------------------------

    def summary(self) -> dict:
        """The run's summary: scenario, seed, versions, every fix, every process."""
        end = self.wall_end or time.monotonic()
        return run_summary(
            self.scenario, overrides=self.overrides, run_id=self.run_id, record=self.record, progress=self.progress,
            fixes=self.records, wall_time_s=end - self.wall_start, processes=self.supervisor.describe(),
            restarted=self.restarted, crashed=self.crashed, rejections_by_source=self.rejections_by_source(),
            log_dir=self.log_dir, recording=self.outputs.recording,
        )

    def rejections_by_source(self) -> dict[str, dict[str, int]]:
        """Input rejected per process (medium, robots, the launcher itself), per kind."""
        mine = {"launcher": dict(self.rejections.counts)} if self.rejections.counts else {}
        return {**self.progress.rejections, **mine}

    def rejection_totals(self) -> dict[str, int]:
        """Input rejected anywhere in the run (medium, robots, the launcher), per kind."""
        return rejection_totals(self.rejections_by_source())

    def write_summary(self) -> dict:
        """The summary, written (whole or not at all) to the summary path if there is one; after
        it the run holds none of its output paths."""
        summary = self.summary()
        self.outputs.write_summary(summary)
        return summary
