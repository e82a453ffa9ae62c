"""Velocity autocorrelation function, paper Eq. (13), by the Futrelle–McGinty method.

Units: time in s* (the sampling interval Δ** is given by the caller), velocities in
v**, so ⟨v(s)·v(0)⟩ is in (ℓ/s*)² and C_vv*(s) is dimensionless.

Method (paper Sec. II, Ref. [7]): the velocities of every particle are stored for
N_Δ samples (default 1024); the block's correlation ⟨v_a(s)v_a(0)⟩ for lags
0..N_Δ−1 is obtained by FFT along time, zero-padded to at least 2·N_Δ so that no
lag wraps around, divided by the number of time origins N_Δ − lag, and averaged
over particles. Each block gives one estimate; the estimates form the *pool*,
an array (n_blocks, n_lag), whose mean is the VACF and whose spread gives its
standard error. Origins never straddle two blocks (as in the paper).
(The inverse FFT is linear, so the particles' power spectra are averaged before
a single inverse transform per component.)

Ground floor: pure functions of arrays (jit/vmap-able):

* :func:`block_vacf_components` (..., nb, N, d) → (..., nb, d), diagonal ⟨v_a(s)v_a(0)⟩;
* :func:`block_vacf` (..., nb, N, d) → (..., nb), the trace ⟨v(s)·v(0)⟩;
* :func:`vacf_direct` the O(nb²) estimator of Eq. (13), the reference for tests;
* :func:`vacf_pool` a stored trajectory (n_samples, N, d) → pool (n_blocks, n_lag);
* :func:`pool_mean_error`, :func:`normalized_vacf` statistics of a pool.

On top: :class:`VACF`, a streaming accumulator (``compute(velocity_block)``).
Partial blocks: samples are buffered until a full block of N_Δ exists; a final
remainder of fewer than N_Δ samples is *dropped* from the pool (``pending`` says
how many), so every pool row is an estimate of equal length and equal weight.
"""
from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import _arguments, _executables, require_x64
from .blocks import (  # noqa: F401  (fft_length, PoolStatistics: re-exported, public since 0.1)
    PoolStatistics,
    fft_length,
    mean_power_autocorrelation,
    normalized_vacf,
    particle_mean_autocorrelation,
    pool_mean_error,
    split_blocks,
)
from .diffusion import green_kubo

require_x64()

__all__ = [
    "fft_length",
    "block_vacf_components",
    "block_vacf",
    "vacf_direct_components",
    "vacf_direct",
    "vacf_pool",
    "pool_mean_error",
    "normalized_vacf",
    "PoolStatistics",
    "VACF",
]


@_executables.jit
def block_vacf_components(velocity: jnp.ndarray) -> jnp.ndarray:
    """Diagonal VACF ⟨v_a(s)v_a(0)⟩ of one block, Eq. (13) with α = β, by FFT.

    Parameters
    ----------
    velocity : (..., nb, N, d) velocities v** of N particles at nb samples Δ** apart
        (any leading batch axes, e.g. independent runs).

    Returns
    -------
    (..., nb, d): for lag = 0..nb−1, (1/N) Σ_i (1/(nb−lag)) Σ_j v_ia(j+lag) v_ia(j), in v**².
    """
    v = jnp.asarray(velocity, dtype=jnp.float64)
    nb = v.shape[-3]
    acf = particle_mean_autocorrelation(v)  # (..., d, nb)
    origins = nb - jnp.arange(nb, dtype=jnp.float64)
    return jnp.moveaxis(acf / origins, -1, -2)


@_executables.jit
def block_vacf(velocity: jnp.ndarray) -> jnp.ndarray:
    """Trace VACF ⟨v(s)·v(0)⟩ of one block (Eq. 13 summed over α = β), shape (..., nb), in v**²."""
    return jnp.sum(block_vacf_components(velocity), axis=-1)


@partial(_executables.jit, static_argnames=("max_lag",))
def vacf_direct_components(velocity: jnp.ndarray, max_lag: int | None = None) -> jnp.ndarray:
    """Direct O(nb²) evaluation of Eq. (13) (diagonal), the reference for the FFT route.

    velocity (nb, N, d) → (n_lag, d) with n_lag = max_lag + 1 (default nb).
    Loops over lags with ``lax.map`` so memory stays O(nb·N·d).
    """
    v = jnp.asarray(velocity, dtype=jnp.float64)
    nb = v.shape[0]
    n_lag = nb if max_lag is None else int(max_lag) + 1
    j = jnp.arange(nb)

    def one_lag(lag):
        # v(j+lag)·v(j) for j < nb−lag; rolled copies are masked, never wrapped in.
        shifted = jnp.roll(v, -lag, axis=0)
        mask = (j < nb - lag)[:, None, None]
        s = jnp.sum(jnp.where(mask, shifted * v, 0.0), axis=(0, 1))
        return s / (v.shape[1] * (nb - lag))

    return jax.lax.map(one_lag, jnp.arange(n_lag))


def vacf_direct(velocity: jnp.ndarray, max_lag: int | None = None) -> jnp.ndarray:
    """Direct O(nb²) trace ⟨v(s)·v(0)⟩, Eq. (13): (nb, N, d) → (n_lag,)."""
    return jnp.sum(vacf_direct_components(velocity, max_lag=max_lag), axis=-1)


def vacf_pool(velocity, block_size: int = 1024, components: bool = False):
    """Pool of block estimates from a stored trajectory (n_samples, N, d).

    The trajectory is cut into ⌊n_samples/block_size⌋ consecutive blocks (the
    remainder is dropped, as in :class:`VACF`); returns (n_blocks, block_size)
    trace estimates, or (n_blocks, block_size, d) with ``components=True``.
    A leading batch axis (B, n_samples, N, d) gives (B, n_blocks, ...).
    """
    block_size = _arguments.integer_at_least("block_size", block_size, 1, "samples per block")
    v = jnp.asarray(velocity, dtype=jnp.float64)
    n = v.shape[-3]
    nblk = n // block_size
    if nblk == 0:
        raise ValueError(f"{n} samples: fewer than one block of {block_size}")
    v = v[..., : nblk * block_size, :, :]
    v = v.reshape(v.shape[:-3] + (nblk, block_size) + v.shape[-2:])
    comp = block_vacf_components(v)
    return comp if components else jnp.sum(comp, axis=-1)


class VACF:
    """Streaming VACF accumulator (Futrelle–McGinty): each ``compute`` *adds* samples.

    Unlike freud's ``compute(..., reset=True)``, a call accumulates by default
    (a run arrives block by block); ``compute(v, reset=True)`` or :meth:`reset`
    starts over. The results raise RuntimeError before the first complete block.

    >>> vacf = VACF(block_size=1024, dt=delta)
    >>> for block in run:                    # SampleBlock's, any nb
    ...     vacf.compute(block.velocity)     # (nb, N, d)
    >>> vacf.normalized, vacf.normalized_error, vacf.pool

    Incoming samples are buffered; every time ``block_size`` samples are
    available one FFT estimate is added to the pool. The engine's block length
    need not equal N_Δ. Leftover samples (< N_Δ) at the end are not used
    (``pending``); call :meth:`reset` to start a new run.

    Parameters
    ----------
    block_size : N_Δ, samples per estimate (the paper uses 1024).
    dt : the sampling interval Δ** in s*, finite and > 0 (used for :attr:`time` and the Green–Kubo integral).
    max_lag : keep lags 0..max_lag (default N_Δ − 1) in the pool.

    A block_size below 2, a dt that is not a finite number > 0 or a negative max_lag raise
    ValueError naming the argument.

    Attributes (NumPy)
    ------------------
    pool : (n_blocks, n_lag) trace estimates ⟨v(s)·v(0)⟩ in v**² — what storage saves.
    pool_components : (n_blocks, n_lag, d) diagonal estimates.
    mean, error : (n_lag,) pooled trace VACF and standard error.
    normalized, normalized_error : C_vv*(s) and its standard error.
    time : (n_lag,) lag times s* = lag·dt.
    """

    def __init__(self, block_size: int = 1024, dt: float = 1.0, max_lag: int | None = None):
        self.block_size = _arguments.integer_at_least("block_size", block_size, 2, "samples per block")
        self.dt = _arguments.positive_finite("dt", dt, "s*")
        if max_lag is not None:
            max_lag = _arguments.integer_at_least("max_lag", max_lag, 0, "the largest lag kept")
        self.n_lag = self.block_size if max_lag is None else min(max_lag + 1, self.block_size)
        self.reset()

    def reset(self) -> "VACF":
        """Drop the pool and the pending samples; return self."""
        self._rows: list = []
        self._buffer: np.ndarray | None = None
        return self

    @property
    def pending(self) -> int:
        """Samples buffered but not yet in a full block (dropped if the run ends here)."""
        return 0 if self._buffer is None else self._buffer.shape[0]

    def _add(self, block) -> None:
        comp = block_vacf_components(block)[: self.n_lag]
        self._rows.append(comp)

    def compute(self, velocity, reset: bool = False) -> "VACF":
        """Add samples (nb, N, d) of every particle's velocity (v**); returns self.

        ``reset=True`` drops everything accumulated before (pool and pending samples).
        """
        if reset:
            self.reset()
        v = np.asarray(velocity, dtype=np.float64)
        if v.ndim != 3:
            raise ValueError(f"velocity block must be (nb, N, d), got {v.shape}")
        if self._buffer is not None and self._buffer.shape[1:] != v.shape[1:]:
            raise ValueError("particle number / dimension changed between blocks")
        blocks, self._buffer = split_blocks(self._buffer, v, self.block_size)
        for blk in blocks:
            self._add(blk)
        return self

    # --- results (NumPy) -------------------------------------------------------
    @property
    def n_blocks(self) -> int:
        """Number of complete blocks in the pool."""
        return len(self._rows)

    @property
    def pool_components(self) -> np.ndarray:
        """Per-block diagonal estimates ⟨v_a(s)v_a(0)⟩, (n_blocks, n_lag, d) in v**²; RuntimeError if empty."""
        if not self._rows:
            raise RuntimeError("no complete block yet: the pool is empty")
        return np.stack([np.asarray(r) for r in self._rows])

    @property
    def pool(self) -> np.ndarray:
        """Per-block trace estimates ⟨v(s)·v(0)⟩, (n_blocks, n_lag) in v**² (what storage saves)."""
        return self.pool_components.sum(axis=-1)

    @property
    def time(self) -> np.ndarray:
        """Lag times s* = lag·dt, (n_lag,)."""
        return self.dt * np.arange(self.n_lag)

    @property
    def mean(self) -> np.ndarray:
        """Pooled trace VACF ⟨v(s)·v(0)⟩ over blocks, (n_lag,) in v**²."""
        return np.asarray(pool_mean_error(self.pool).mean)

    @property
    def error(self) -> np.ndarray:
        """Standard error of :attr:`mean` over blocks, (n_lag,) in v**²."""
        return np.asarray(pool_mean_error(self.pool).error)

    @property
    def mean_components(self) -> np.ndarray:
        """Pooled diagonal VACF per component, (n_lag, d) in v**²."""
        return np.asarray(pool_mean_error(self.pool_components).mean)

    @property
    def normalized(self) -> np.ndarray:
        """Normalized VACF of Eq. (13), C_vv*(s) = ⟨v(s)·v(0)⟩/⟨v(0)·v(0)⟩ (dimensionless), (n_lag,)."""
        return np.asarray(normalized_vacf(self.pool).mean)

    @property
    def normalized_error(self) -> np.ndarray:
        """Standard error of :attr:`normalized` over blocks (delta method, :func:`normalized_vacf`), (n_lag,)."""
        return np.asarray(normalized_vacf(self.pool).error)

    def green_kubo(self, dimension: int = 3, **kw):
        """Green–Kubo D** of the pool (:func:`analysis.diffusion.green_kubo`), as NumPy."""
        res = green_kubo(self.pool, self.dt, dimension, **kw)
        return type(res)(*(np.asarray(x) if i < len(res) - 1 else x for i, x in enumerate(res)))

    # --- persistence -------------------------------------------------------------
    def state(self) -> dict:
        """Everything needed to resume or re-analyse: NumPy arrays and scalars.

        ``pool_components`` (n_blocks, n_lag, d) — the trace pool is its sum over
        the last axis — and ``pending`` (n_pending, N, d), the samples of an
        unfinished block (needed only to resume a run mid-block).
        """
        d = self._rows[0].shape[-1] if self._rows else (self._buffer.shape[-1] if self._buffer is not None else 0)
        pool = self.pool_components if self._rows else np.zeros((0, self.n_lag, d))
        pend = self._buffer if self._buffer is not None else np.zeros((0, 0, d))
        return {"block_size": self.block_size, "dt": self.dt, "n_lag": self.n_lag,
                "pool_components": pool, "pending": pend}

    @classmethod
    def from_state(cls, state: dict) -> "VACF":
        """Rebuild an accumulator from :meth:`state` (e.g. read back from storage)."""
        obj = cls(int(state["block_size"]), float(state["dt"]), max_lag=int(state["n_lag"]) - 1)
        pool = np.asarray(state["pool_components"], np.float64)
        obj._rows = [jnp.asarray(r) for r in pool]
        pend = np.asarray(state.get("pending", np.zeros((0, 0, 0))), np.float64)
        obj._buffer = pend.copy() if pend.shape[0] else None
        return obj

    def __repr__(self) -> str:
        return (f"VACF(block_size={self.block_size}, dt={self.dt}, n_blocks={self.n_blocks}, "
                f"pending={self.pending})")
