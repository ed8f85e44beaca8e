"""Signal models: the mean received power at a distance, each packet's noisy reading, and the
range a mean reading inverts to.

Two models share one interface:


- :class:`WebotsModel` (default, the seed paper's simulator): ``S = P / d**2`` and each packet's
  reading is ``S * (1 + sigma * n)`` with ``n ~ N(0, 1)`` (Webots ``signalStrengthNoise``: the
  standard deviation is proportional to the signal). Readings are linear power.
- :class:`LogDistanceModel`: ``RSSI = P0 - 10 * eta * log10(d / d0) + sigma_dB * n`` in dBm
  (log-distance path loss with log-normal shadowing, drawn per packet).

"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_LN10 = np.log(10.0)


@dataclass(frozen=True)
class WebotsModel:
    """Inverse-square signal with relative Gaussian noise (Webots Receiver semantics).

    Parameters
    ----------
    power : float
        Emitter power ``P`` (linear); ``S = P / d**2`` at distance ``d`` metres.
    sigma : float
        Relative noise: a packet reads ``S * (1 + sigma * n)``, ``n ~ N(0, 1)``.
    """

    power: float = 1.0
    sigma: float = 0.1

    def mean_power(self, distance: np.ndarray) -> np.ndarray:
        """Noise-free received power ``P / d**2`` (linear)."""
        return self.power / np.square(distance)

    def measure(self, total_power: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Per-packet readings ``S_total * (1 + sigma * n)``; linear, may be <= 0 at high sigma."""
        return total_power * (1.0 + self.sigma * normals)

    def reading_moments(self, distance: np.ndarray, packets: int | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of the mean of ``K`` packets' readings at ``distance``
        (m): ``N(S, (sigma S)^2 / K)`` with ``S = P / d^2`` (linear)."""
        s = self.mean_power(distance)
        return s, self.sigma * s / np.sqrt(packets)

    def range_from_reading(self, reading: np.ndarray) -> np.ndarray:
        """Invert a mean reading: ``d = sqrt(P / S)``; only valid for ``S > 0``."""
        return np.sqrt(self.power / reading)

    def valid_reading(self, reading: np.ndarray) -> np.ndarray:
        """Mask of mean readings that can be inverted (finite and > 0)."""
        return np.isfinite(reading) & (reading > 0.0)

    def range_information(self, distance: np.ndarray, packets: int | np.ndarray) -> np.ndarray:
        """Fisher information about ``d`` in the mean of ``K`` packets, in 1/m^2.

        The mean reading is ``N(S, sigma^2 S^2 / K)``; with mean and variance both functions of
        ``d`` the Gaussian Fisher information is ``(S'/S)^2 (K / sigma^2 + 2)`` with
        ``S'/S = -2 / d``.
        """
        return (4.0 / np.square(distance)) * (np.asarray(packets) / self.sigma**2 + 2.0)


@dataclass(frozen=True)
class LogDistanceModel:
    """Log-distance path loss with log-normal shadowing, in dBm.

    Parameters
    ----------
    p0_dbm : float
        Received power at the reference distance, dBm.
    d0_m : float
        Reference distance, metres.
    exponent : float
        Path-loss exponent ``eta`` (2 in free space).
    sigma_db : float
        Shadowing standard deviation per packet, dB.
    """

    p0_dbm: float = -40.0
    d0_m: float = 1.0
    exponent: float = 2.0
    sigma_db: float = 4.0

    def mean_power(self, distance: np.ndarray) -> np.ndarray:
        """Noise-free received power in mW: ``10 ** ((P0 - 10 eta log10(d / d0)) / 10)``."""
        return 10.0 ** (self.p0_dbm / 10.0) * (np.asarray(distance) / self.d0_m) ** (-self.exponent)

    def measure(self, total_power: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Per-packet readings in dBm: ``10 log10(P_total) + sigma_dB * n``."""
        return 10.0 * np.log10(total_power) + self.sigma_db * normals

    def reading_moments(self, distance: np.ndarray, packets: int | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of the mean of ``K`` packets' readings at ``distance``
        (m): ``N(P0 - 10 eta log10(d / d0), sigma_dB^2 / K)`` in dBm."""
        mu = self.p0_dbm - 10.0 * self.exponent * np.log10(np.asarray(distance) / self.d0_m)
        return mu, np.broadcast_to(self.sigma_db / np.sqrt(packets), np.shape(mu))

    def range_from_reading(self, reading: np.ndarray) -> np.ndarray:
        """Invert a mean reading: ``d = d0 * 10 ** ((P0 - RSSI) / (10 eta))``."""
        return self.d0_m * 10.0 ** ((self.p0_dbm - np.asarray(reading)) / (10.0 * self.exponent))

    def valid_reading(self, reading: np.ndarray) -> np.ndarray:
        """Mask of mean readings that can be inverted (finite; any dBm value is a power)."""
        return np.isfinite(reading)

    def range_information(self, distance: np.ndarray, packets: int | np.ndarray) -> np.ndarray:
        """Fisher information about ``d`` in the mean of ``K`` dBm readings, in 1/m^2.

        ``d mu / d d = -10 eta / (d ln 10)`` and the mean has variance ``sigma_dB^2 / K``.
        """
        slope = 10.0 * self.exponent / (np.asarray(distance) * _LN10)
        return np.square(slope) * np.asarray(packets) / self.sigma_db**2


RadioModel = WebotsModel | LogDistanceModel
