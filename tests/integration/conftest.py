import pytest

from swarm.testing import SwarmRun
from swarm.wire.bus import Bus, BusConfig

pytestmark = pytest.mark.integration


@pytest.fixture
def bus_to():
    """Open a Bus to a run's router, closed when the test ends: ``bus_to(run)`` joins a
    :class:`SwarmRun` as one of its services (the launcher's credentials and the run's TLS: runs
    are secured by default), ``bus_to(endpoint)`` is a plain session with no credentials."""
    opened = []

    def connect(target: SwarmRun | str) -> Bus:
        config = target.launcher.service_bus_config() if isinstance(target, SwarmRun) else BusConfig(connect=(target,))
        bus = Bus(config)
        opened.append(bus)
        return bus

    yield connect
    for bus in opened:
        bus.close()
