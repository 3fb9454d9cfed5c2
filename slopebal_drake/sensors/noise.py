"""Seeded, reproducible sensor noise and bias (off by default).

A noise sample is a function of ``(seed, k)`` only, where ``k = round(t / period)`` is the
sample index, so a sensor output evaluated several times in one step, or in a re-run, gives the
same value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_CHUNK = 4096  # samples generated at once per stream


@dataclass(frozen=True)
class SensorNoise:
    """White Gaussian noise plus a constant bias on every component of a sensor output.

    The defaults (zero ``std`` and ``bias``) are "off": ideal sensors.  The paper gives no
    sensor noise figures; a scenario's ``sensors:`` section sets them
    (:func:`slopebal_drake.diagram.sensor_config_from_scenario`).

    Attributes:
        std: standard deviation, a scalar or one value per component (output units); default 0.
        bias: constant offset, a scalar or one value per component (output units); default 0.
        seed: random seed [-].
        period: sample period of the noise [s] (the noise is held within a period); default
            1 ms, the controller period.
    """

    std: float | tuple[float, ...] = 0.0
    bias: float | tuple[float, ...] = 0.0
    seed: int = 0
    period: float = 1e-3

    def __post_init__(self):
        for name in ("std", "bias"):
            value = getattr(self, name)
            try:  # numpy would read the text "0.1" as a number: refuse text outright
                values = np.asarray(value, dtype=float) if not isinstance(value, str) \
                    else np.array([np.nan])
            except (TypeError, ValueError):
                values = np.array([np.nan])
            if values.ndim > 1 or not np.all(np.isfinite(values)):
                raise ValueError(f"SensorNoise.{name} must be a finite number or a list of "
                                 f"finite numbers (got {getattr(self, name)!r})")
        if np.any(np.asarray(self.std, dtype=float) < 0):
            raise ValueError(f"SensorNoise.std must be >= 0 (got {self.std!r})")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer) \
                or self.seed < 0:
            raise ValueError(f"SensorNoise.seed must be an integer >= 0 (got {self.seed!r})")
        if not (isinstance(self.period, int | float) and math.isfinite(self.period)
                and self.period > 0):
            raise ValueError(f"SensorNoise.period must be finite and > 0 s (got {self.period!r})")

    def is_off(self) -> bool:
        """True when both std and bias are zero."""
        return not (np.any(np.asarray(self.std)) or np.any(np.asarray(self.bias)))


class NoiseStream:
    """Draws the samples of one :class:`SensorNoise` for a ``dim``-vector output.

    Args:
        noise: the noise options (None: off).
        dim: output size.
        stream: extra integer mixed into the seed (e.g. 0 for left, 1 for right).
    """

    def __init__(self, noise: SensorNoise | None, dim: int, stream: int = 0):
        self._noise = noise if noise is not None else SensorNoise()
        self._dim = dim
        self._stream = stream
        for name in ("std", "bias"):
            size = np.asarray(getattr(self._noise, name)).size
            if np.ndim(getattr(self._noise, name)) and size not in (1, dim):
                raise ValueError(f"SensorNoise.{name} must be one number or {dim} (one per "
                                 f"component of this sensor), got {size}")
        self._std = np.broadcast_to(np.asarray(self._noise.std, dtype=float), (dim,)).copy()
        self._bias = np.broadcast_to(np.asarray(self._noise.bias, dtype=float), (dim,)).copy()
        self._off = self._noise.is_off()
        self._chunk_index = -1
        self._chunk = np.zeros((_CHUNK, dim))

    @property
    def off(self) -> bool:
        """True when the stream adds nothing."""
        return self._off

    def sample(self, t: float) -> np.ndarray:
        """Noise + bias (dim,) at time ``t`` [s]."""
        if self._off:
            return np.zeros(self._dim)
        k = int(round(t / self._noise.period))
        c, i = divmod(k, _CHUNK)
        if c != self._chunk_index:
            rng = np.random.default_rng([self._noise.seed, self._stream, c])
            self._chunk = rng.standard_normal((_CHUNK, self._dim))
            self._chunk_index = c
        return self._bias + self._std * self._chunk[i]
