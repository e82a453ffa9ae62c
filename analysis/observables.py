"""Static observables of the steady state: a2, T**, ζ* (paper Sec. II, Eq. 10).

Units: velocities v**, T** = ⟨v**²⟩/d (m = 1), time s*; ζ* and w* are the
paper's dimensionless rates (docs/theory.md §1).

* Fourth cumulant (Sonine coefficient) a2 = (d/(d+2))⟨v⁴⟩/⟨v²⟩² − 1, 0 for a
  Maxwellian: :func:`fourth_cumulant`, :func:`a2_from_moments`, and the
  streaming :class:`VelocityMoments` (per-block ⟨v²⟩, ⟨v⁴⟩; jackknife error over
  blocks).
* Steady temperature: :func:`steady_temperature`, the mean of the T**(s*) series
  with a block-averaged standard error (Flyvbjerg–Petersen blocking, see
  :func:`blocking_error`) that accounts for the correlation of successive samples.
* Cooling rate measured by the simulation, Eq. (10): ζ* = w*/√(2⟨T**⟩)
  (:func:`measured_cooling_rate`; ``cooling_rate`` is its deprecated alias,
  not to be confused with :func:`analysis.theory.cooling_rate`, the Enskog ζ*).
"""
from __future__ import annotations

import warnings
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from . import _executables, require_x64
from .blocks import padded_row_count

require_x64()

__all__ = [
    "velocity_moments",
    "a2_from_moments",
    "fourth_cumulant",
    "VelocityMoments",
    "block_means",
    "Blocking",
    "blocking_error",
    "SteadyTemperature",
    "steady_temperature",
    "TemperatureSeries",
    "CoolingRate",
    "measured_cooling_rate",
    "cooling_rate",
]


# ------------------------------------------------------------------ a2
#: Leave-one-out means of VelocityMoments.a2_error computed at once (memory: 16 n bytes each).
JACKKNIFE_BATCH = 256

@_executables.jit
def velocity_moments(velocity):
    """(⟨v²⟩, ⟨v⁴⟩) over particles of each sample: (..., N, d) → two arrays (...)."""
    v = jnp.asarray(velocity, jnp.float64)
    v2 = jnp.sum(v * v, axis=-1)
    return jnp.mean(v2, axis=-1), jnp.mean(v2 * v2, axis=-1)


def a2_from_moments(m2, m4, dimension: int = 3):
    """a2 = (d/(d+2)) m4/m2² − 1, with m2 = ⟨v²⟩, m4 = ⟨v⁴⟩ (|v|⁴)."""
    return _a2(jnp.asarray(m2, jnp.float64), jnp.asarray(m4, jnp.float64), float(dimension))


@_executables.jit
def _a2(m2, m4, dimension):
    return dimension / (dimension + 2.0) * m4 / m2**2 - 1.0


def fourth_cumulant(velocity, dimension: int | None = None):
    """a2 of all velocities given, (..., N, d) pooled over every sample and particle.

    (For an error bar use :class:`VelocityMoments`, which keeps per-block moments.)
    """
    v = jnp.asarray(velocity, jnp.float64)
    d = v.shape[-1] if dimension is None else dimension
    v2 = jnp.sum(v * v, axis=-1)
    return a2_from_moments(jnp.mean(v2), jnp.mean(v2 * v2), d)


class VelocityMoments:
    """Streaming ⟨v²⟩, ⟨v⁴⟩ per block and a2 with a jackknife error over blocks.

    >>> mom = VelocityMoments()
    >>> for block in run: mom.compute(block.velocity)   # (nb, N, d) each
    >>> mom.a2, mom.a2_error, mom.temperature

    Each ``compute`` call is one block (one pool row: ``pool`` (n_blocks, 2) of
    ⟨v²⟩, ⟨v⁴⟩, and ``weights`` (n_blocks,) the samples per block). The
    jackknife over blocks handles both the nonlinearity of a2 and (for blocks
    longer than the correlation time) the correlation of successive samples.
    """

    def __init__(self, dimension: int | None = None):
        self.dimension = dimension
        self._rows: list = []
        self._w: list = []

    def compute(self, velocity) -> "VelocityMoments":
        """Add one block of velocities, (nb, N, d) or (N, d), in v**; return self.

        The block's ⟨v²⟩ and ⟨v⁴⟩ over samples and particles become one pool row,
        weighted by its nb samples.
        """
        v = jnp.asarray(velocity, jnp.float64)
        if v.ndim == 2:
            v = v[None]
        if self.dimension is None:
            self.dimension = v.shape[-1]
        m2, m4 = velocity_moments(v)
        self._rows.append(np.array([float(jnp.mean(m2)), float(jnp.mean(m4))]))
        self._w.append(v.shape[0])
        return self

    def add_moments(self, m2: float, m4: float, samples: int) -> "VelocityMoments":
        """Add one block given its moments (e.g. from analysis.block_program).

        Parameters
        ----------
        m2, m4 : float
            The block's ⟨v²⟩ and ⟨v⁴⟩ over samples and particles (v**², v**⁴).
        samples : int
            Samples in the block (the row's weight).
        """
        self._rows.append(np.array([float(m2), float(m4)]))
        self._w.append(int(samples))
        return self

    @property
    def pool(self) -> np.ndarray:
        """Per-block moments (⟨v²⟩, ⟨v⁴⟩), (n_blocks, 2) in v**² and v**⁴."""
        return np.array(self._rows).reshape(-1, 2)

    @property
    def weights(self) -> np.ndarray:
        """Samples per block, (n_blocks,) float64: the weights of the pool rows."""
        return np.array(self._w, dtype=np.float64)

    def _need_rows(self) -> None:
        if not self._rows:
            raise RuntimeError("no block yet: call compute() first")

    def _a2(self, rows, w):
        m = np.average(rows, axis=0, weights=w)
        # 0-d arrays, not NumPy scalars, which jnp.asarray converts with an XLA program
        return float(a2_from_moments(m[0:1].reshape(()), m[1:2].reshape(()), self.dimension))

    @property
    def a2(self) -> float:
        """a2 of everything seen (dimensionless); RuntimeError before the first block."""
        self._need_rows()
        return self._a2(self.pool, self.weights)

    @property
    def a2_error(self) -> float:
        """Jackknife standard error of a2 over blocks (NaN with one block)."""
        self._need_rows()
        rows, w = self.pool, self.weights
        n = rows.shape[0]
        if n < 2:
            return float("nan")
        # the leave-one-out means JACKKNIFE_BATCH at a time (row i of `keep`: every block but i, in
        # order, so each mean is np.average's of np.delete's), then a2 of all of them in one call
        j = np.arange(1, n)[None, :]
        m = np.empty((n, 2))
        for start in range(0, n, JACKKNIFE_BATCH):
            keep = j - (j <= np.arange(start, min(start + JACKKNIFE_BATCH, n))[:, None])
            others = rows[keep]
            m[start:start + len(keep)] = np.average(others, axis=1,
                                                    weights=np.broadcast_to(w[keep][..., None], others.shape))
        # padded with copies of the first mean: one compiled a2 for nearby block counts
        m = np.concatenate([m, np.broadcast_to(m[:1], (padded_row_count(n) - n, 2))])
        loo = np.asarray(a2_from_moments(m[:, 0], m[:, 1], self.dimension))[:n]
        return float(np.sqrt((n - 1) / n * np.sum((loo - loo.mean()) ** 2)))

    def state(self) -> dict:
        """Return the dimension, pool and weights as NumPy arrays (storage/resume)."""
        return {"dimension": self.dimension, "pool": self.pool, "weights": self.weights}

    @classmethod
    def from_state(cls, state: dict) -> "VelocityMoments":
        """Rebuild the accumulator from :meth:`state`."""
        obj = cls(None if state["dimension"] is None else int(state["dimension"]))
        obj._rows = [np.asarray(r, np.float64) for r in np.asarray(state["pool"]).reshape(-1, 2)]
        obj._w = [float(w) for w in np.asarray(state["weights"]).reshape(-1)]
        return obj

    @property
    def temperature(self) -> float:
        """T** = ⟨v²⟩/d over everything seen; RuntimeError before the first block."""
        self._need_rows()
        return float(np.average(self.pool[:, 0], weights=self.weights) / self.dimension)


# ------------------------------------------------------------------ block averages, T**
def block_means(x, block_length: int) -> np.ndarray:
    """Means of consecutive blocks of ``block_length`` samples (remainder dropped)."""
    x = np.asarray(x, np.float64).reshape(-1)
    nb = x.size // block_length
    return x[: nb * block_length].reshape(nb, block_length).mean(axis=1)


class Blocking(NamedTuple):
    """Blocking analysis of a correlated series (Flyvbjerg & Petersen 1989): the chosen error and every level."""

    error: float          # chosen standard error of the mean
    level: int            # chosen blocking level (block length 2**level)
    errors: np.ndarray    # standard error at each level
    error_errors: np.ndarray  # its uncertainty, err/√(2(n_l − 1))
    n_blocks: np.ndarray  # blocks at each level


def blocking_error(x, min_blocks: int = 16) -> Blocking:
    """Estimate the standard error of the mean of a correlated series (Flyvbjerg & Petersen 1989).

    The series is halved repeatedly (block length 2^l); at each level the naive
    error σ_l/√n_l is computed. It grows with l until blocks are longer than the
    correlation time, then plateaus. Chosen level: the first l whose error is not
    exceeded by the next level's beyond the next level's own uncertainty
    (err_{l+1} ≤ err_l + δerr_{l+1}); if the error keeps growing until fewer than
    ``min_blocks`` blocks remain, the last level with ≥ ``min_blocks`` blocks
    (then the error is a lower bound: the series is too short).
    """
    x = np.asarray(x, np.float64).reshape(-1)
    errs, derrs, nbs = [], [], []
    y = x
    while y.size >= min_blocks:
        n = y.size
        e = np.std(y, ddof=1) / np.sqrt(n)
        errs.append(e)
        derrs.append(e / np.sqrt(2.0 * (n - 1)))
        nbs.append(n)
        m = n // 2
        y = 0.5 * (y[: 2 * m : 2] + y[1 : 2 * m : 2])
    if not errs:
        raise ValueError(f"series of {x.size} samples: fewer than {min_blocks}")
    errs, derrs, nbs = np.array(errs), np.array(derrs), np.array(nbs)
    level = len(errs) - 1
    for candidate in range(len(errs) - 1):
        if errs[candidate + 1] <= errs[candidate] + derrs[candidate + 1]:
            level = candidate
            break
    return Blocking(float(errs[level]), level, errs, derrs, nbs)


class SteadyTemperature(NamedTuple):
    """Steady T** of Eq. (10) from a T**(s*) series: mean, blocking error, samples, inefficiency."""

    mean: float            # ⟨T**⟩
    error: float           # standard error (blocking)
    n_samples: int
    correlation_samples: float  # statistical inefficiency, (error/naive error)² ≈ 2τ/Δ


def steady_temperature(temperature, discard: int = 0, min_blocks: int = 16) -> SteadyTemperature:
    """Steady T** of Eq. (10): mean of the T**(s*) series, blocking standard error.

    temperature : (n_samples,) instantaneous T** (SampleBlock.temperature), from
        the production run; ``discard`` leading samples are dropped (transient).
    """
    t = np.asarray(temperature, np.float64).reshape(-1)[discard:]
    b = blocking_error(t, min_blocks=min_blocks)
    naive = b.errors[0]
    ineff = (b.error / naive) ** 2 if naive > 0 else 1.0
    return SteadyTemperature(float(t.mean()), b.error, int(t.size), float(ineff))


class TemperatureSeries:
    """Streaming T**(s*) series (one scalar per sample) → :func:`steady_temperature`."""

    def __init__(self):
        self._t: list = []
        self._T: list = []

    def compute(self, temperature, time=None) -> "TemperatureSeries":
        """Append instantaneous T** values (one per sample) and their times s*; return self.

        Without ``time`` the times are stored as NaN.
        """
        T = np.asarray(temperature, np.float64).reshape(-1)
        self._T.append(T)
        self._t.append(np.full(T.shape, np.nan) if time is None else np.asarray(time, np.float64).reshape(-1))
        return self

    @property
    def temperature(self) -> np.ndarray:
        """All T** values seen, (n_samples,) in T** units."""
        return np.concatenate(self._T) if self._T else np.zeros(0)

    @property
    def time(self) -> np.ndarray:
        """Sample times s* of :attr:`temperature`, (n_samples,) (NaN where none were given)."""
        return np.concatenate(self._t) if self._t else np.zeros(0)

    def state(self) -> dict:
        """Return the times and T** series as NumPy arrays (storage/resume)."""
        return {"time": self.time, "temperature": self.temperature}

    @classmethod
    def from_state(cls, state: dict) -> "TemperatureSeries":
        """Rebuild the series from :meth:`state`."""
        return cls().compute(state["temperature"], state["time"])

    def steady(self, discard: int = 0) -> SteadyTemperature:
        """Return the steady T** of Eq. (10), dropping ``discard`` leading samples; see :func:`steady_temperature`."""
        return steady_temperature(self.temperature, discard=discard)


# ------------------------------------------------------------------ ζ*
class CoolingRate(NamedTuple):
    """Measured cooling rate ζ* (dimensionless, Eq. 10) and its standard error."""

    zeta: float
    error: float


def measured_cooling_rate(w_star: float, temperature: float, temperature_error: float = 0.0) -> CoolingRate:
    """Cooling rate measured by the simulation, ζ* = w*/√(2⟨T**⟩), paper Eq. (10).

    Parameters
    ----------
    w_star : float
        The thermostat rate w* of the scaled dynamics (dimensionless).
    temperature : float
        The steady ⟨T**⟩ of the production run (reduced units, m = 1).
    temperature_error : float
        Standard error of ⟨T**⟩.

    Returns
    -------
    CoolingRate
        ζ* and δζ* = ζ*·δT/(2T) (first-order propagation).
    """
    zeta = float(w_star) / np.sqrt(2.0 * float(temperature))
    return CoolingRate(zeta, abs(zeta) * float(temperature_error) / (2.0 * float(temperature)))


def cooling_rate(w_star: float, temperature: float, temperature_error: float = 0.0) -> CoolingRate:
    """Return :func:`measured_cooling_rate` (Eq. 10) under its deprecated name; warns (DeprecationWarning)."""
    warnings.warn("analysis.observables.cooling_rate is renamed measured_cooling_rate "
                  "(analysis.theory.cooling_rate is the Enskog one)", DeprecationWarning, stacklevel=2)
    return measured_cooling_rate(w_star, temperature, temperature_error)
