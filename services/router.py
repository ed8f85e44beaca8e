"""The Zenoh router every swarm process connects to (a Python session in router mode: no
zenohd exists on PyPI). Stops cleanly on SIGINT/SIGTERM."""

from __future__ import annotations

from swarm.bus import run_router
from swarm.process import Mailbox, setup_logging, stop_on_signals


def serve_router(listen: tuple[str, ...], lease_ms: int | None = None) -> int:
    """Route until a signal arrives; returns the exit code."""
    log = setup_logging("router")
    mailbox = Mailbox()
    stop_on_signals(mailbox)
    log.info("listening on %s", ", ".join(listen))
    run_router(listen, stop=lambda timeout: mailbox.take(timeout) is not None, lease_ms=lease_ms)
    return 0
