"""Unit-test configuration: hypothesis without per-example deadlines.

The default 200 ms deadline is a timing threshold; on a loaded 2-core machine it fails tests
for no reason of theirs, so the unit suite switches it off (the examples stay the same).
"""

from hypothesis import settings

settings.register_profile("unit", deadline=None)
settings.load_profile("unit")
