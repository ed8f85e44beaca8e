"""Counter-based random streams.

Every random number in a run is a pure function of its counter words: ``(seed, stream, *counters)``, for
example ``(seed, "rssi", sender, receiver robot, receiver index, tick, slot)``. Nothing is drawn
from a stateful generator, so the numbers do not depend on the order packets are processed in,
on process scheduling, or on which other robots exist. This is what lets the batch simulator
and the distributed runtime produce bit-identical readings.

The hash is SplitMix64's finalizer (Steele, Lea & Flood, "Fast splittable pseudorandom number
generators", OOPSLA 2014) chained over the counter words; it is vectorized with numpy ``uint64``
arithmetic, which wraps modulo 2**64 as the algorithm requires.
"""

from __future__ import annotations

import numpy as np

try:  # CPython's built-in BLAKE2; ``hashlib`` would load OpenSSL (~3.6 MiB per process) to reach it
    from _blake2 import blake2b
except ImportError:  # other interpreters
    from hashlib import blake2b

# The constants are 0-d arrays, not numpy or Python scalars: numpy 2 converts a scalar operand on
# every call, which costs about as much as the operation itself on the few hundred draws of a
# tick. The values, and so every bit drawn, are the same.
_GAMMA = np.array(0x9E3779B97F4A7C15, dtype=np.uint64)
_MUL1 = np.array(0xBF58476D1CE4E5B9, dtype=np.uint64)
_MUL2 = np.array(0x94D049BB133111EB, dtype=np.uint64)
_S30, _S27, _S31, _S11 = (np.array(s, dtype=np.uint64) for s in (30, 27, 31, 11))
_TWO_POW_M53 = np.array(2.0**-53)
_ONE, _MINUS_TWO, _TWO_PI = np.array(1.0), np.array(-2.0), np.array(2.0 * np.pi)
_MASK64 = (1 << 64) - 1


def name_word(name: str) -> int:
    """A stable 64-bit counter word for a name (robot id, stream name); unlike ``hash()``, never salted."""
    return int.from_bytes(blake2b(name.encode(), digest_size=8).digest(), "little")


def _mix(z: np.ndarray) -> np.ndarray:
    # SplitMix64 finalizer: z ^= z >> 30; z *= M1; z ^= z >> 27; z *= M2; z ^= z >> 31.
    z = (z ^ (z >> _S30)) * _MUL1
    z = (z ^ (z >> _S27)) * _MUL2
    return z ^ (z >> _S31)


def hash_words(*words: int | np.ndarray, state: np.ndarray | None = None) -> np.ndarray:
    """Hash broadcast integer counter words into uniformly distributed ``uint64`` values.

    Every word is taken modulo 2**64, Python ints and integer arrays alike (``-1`` is
    ``2**64 - 1``). ``state`` is the hash of the words before these (``hash_words(a, b, c)``
    equals ``hash_words(c, state=hash_words(a, b))``), so a constant prefix is hashed once."""
    # ``h`` is an array of at least one dimension throughout, and numpy array (unlike scalar)
    # integer arithmetic wraps modulo 2**64 without a warning: no ``errstate`` is needed.
    h = np.zeros(1, dtype=np.uint64) if state is None else state  # broadcasts to the words' shape
    for w in words:
        if isinstance(w, int):  # numpy refuses a negative Python int as uint64; an array wraps
            w &= _MASK64
        h = _mix(h + _GAMMA ^ np.asarray(w, dtype=np.uint64))
    return h


def uniform(*words: int | np.ndarray, state: np.ndarray | None = None) -> np.ndarray:
    """Uniform floats in [0, 1), one per broadcast set of counter words."""
    return (hash_words(*words, state=state) >> _S11).astype(np.float64) * _TWO_POW_M53


def normal(*words: int | np.ndarray, state: np.ndarray | None = None) -> np.ndarray:
    """Standard normal floats, one per broadcast set of counter words (Box-Muller on two derived uniforms)."""
    h = hash_words(*words, state=state)
    h2 = _mix(h + _GAMMA)
    u1 = ((h >> _S11).astype(np.float64) + _ONE) * _TWO_POW_M53  # (0, 1]: log is finite
    u2 = (h2 >> _S11).astype(np.float64) * _TWO_POW_M53
    return np.sqrt(_MINUS_TWO * np.log(u1)) * np.cos(_TWO_PI * u2)


class Stream:
    """A named random stream of one run: ``Stream(seed, "rssi").normal(sender, tick, ...)``."""

    __slots__ = ("_state",)

    def __init__(self, seed: int, name: str) -> None:
        # The counter words (seed, name, *counters) always start with these two words: hash them once.
        self._state = hash_words(int(seed), name_word(name))

    def state(self, *counters: int | np.ndarray) -> np.ndarray:
        """The hash of this stream's counter words up to ``counters``, to continue with the module's
        functions: ``normal(*more, state=s.state(*counters)) == s.normal(*counters, *more)``.
        Lets a caller hash counters that never change once."""
        return hash_words(*counters, state=self._state.copy())  # never the stream's own array

    def uniform(self, *counters: int | np.ndarray) -> np.ndarray:
        """Uniform [0, 1) draws of the counter words ``counters``."""
        return uniform(*counters, state=self._state)

    def normal(self, *counters: int | np.ndarray) -> np.ndarray:
        """Standard normal draws of the counter words ``counters``."""
        return normal(*counters, state=self._state)
