"""The Zenoh router every swarm process connects to (a Python session in router mode: no
zenohd exists on PyPI). Stops cleanly on SIGINT/SIGTERM."""

from __future__ import annotations

from swarm.wire.bus import BusConfig, run_router
from swarm.runtime.process import Mailbox, setup_logging, stop_on_signals


def serve_router(config: BusConfig) -> int:
    """Route until a signal arrives; returns the exit code."""
    log = setup_logging("router")
    mailbox = Mailbox()
    stop_on_signals(mailbox)
    secured = " with authentication and access control" if config.access_control else ""
    log.info("listening on %s%s", ", ".join(config.listen), secured)
    run_router(config, stop=lambda timeout: mailbox.take(timeout) is not None)
    return 0
