import pytest

from swarm.wire.bus import Bus, BusConfig

pytestmark = pytest.mark.integration


@pytest.fixture
def bus_to():
    """Open a Bus to a run's router endpoint; closed when the test ends."""
    opened = []

    def connect(endpoint: str) -> Bus:
        bus = Bus(BusConfig(connect=(endpoint,)))
        opened.append(bus)
        return bus

    yield connect
    for bus in opened:
        bus.close()
