"""Seeded, reproducible sensor noise and bias (off by default).

A noise sample is a function of ``(seed, k)`` only, where ``k = round(t / period)`` is the
sample index, so a sensor output evaluated several times in one step, or in a re-run, gives the
same value.
"""

from __future__ import annotations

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
