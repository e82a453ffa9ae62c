"""Block tools shared by the correlation estimators: FFT lengths, block buffering, pool statistics.

A *pool* is an array (n_blocks, ...) of per-block estimates (one row per block of
N_Δ samples, Futrelle & McGinty, paper Sec. II); its mean is the estimate and
std(ddof=1)/√n_blocks its standard error. :mod:`analysis.correlation` (VACF,
Eq. 13) and :mod:`analysis.diffusion` (MSD, Eqs. 11-12) both build on this
module; it imports neither of them, so imports run one way:
blocks → correlation → diffusion.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import _executables, require_x64

require_x64()

#: Fewest rows a pool is padded to (:func:`padded_row_count`).
MIN_PADDED_ROWS = 8

__all__ = [
    "fft_length",
    "mean_power_autocorrelation",
    "PARTICLE_CHUNK",
    "particle_mean_autocorrelation",
    "split_blocks",
    "PoolStatistics",
    "MIN_PADDED_ROWS",
    "padded_row_count",
    "pad_rows",
    "row_mask",
    "masked_mean_error",
    "masked_normalized_mean_error",
    "pool_mean_error",
    "normalized_vacf",
]


def fft_length(n: int) -> int:
    """Smallest power of two ≥ 2n − 1: the zero-padded FFT length for n samples (no wrap-around).

    Parameters
    ----------
    n : int
        Samples per series.

    Returns
    -------
    int
        The FFT length.
    """
    return 1 << int(max(2 * n - 1, 1)).bit_length()


def mean_power_autocorrelation(x: jnp.ndarray, mean_axes: tuple) -> jnp.ndarray:
    """Σ_j x(j+lag)x(j), lags 0..n−1, averaged over ``mean_axes``; time is the last axis.

    Zero-padded FFT (length ≥ 2n, no wrap-around, Wiener–Khinchin). The inverse
    transform is linear, so the power spectra are averaged first and only one
    inverse FFT per remaining series is done.

    Parameters
    ----------
    x : (..., n) array
        Series along the last axis (any units u).
    mean_axes : tuple of int
        Axes averaged over (e.g. the particle axis).

    Returns
    -------
    (..., n) array, in u²
        The sums over origins (not yet divided by the number of origins n − lag).
    """
    n = x.shape[-1]
    nfft = fft_length(n)
    f = jnp.fft.rfft(x, n=nfft, axis=-1)
    power = jnp.mean(f.real**2 + f.imag**2, axis=mean_axes)
    return jnp.fft.irfft(power, n=nfft, axis=-1)[..., :n]


#: Particles per step of :func:`particle_mean_autocorrelation`: 8 particles × d = 3 series of
#: 2048 complex frequencies are 0.4 MB, within a core's L2 cache (docs/performance.md).
PARTICLE_CHUNK = 8


def particle_mean_autocorrelation(x: jnp.ndarray, chunk: int = PARTICLE_CHUNK) -> jnp.ndarray:
    """Σ_j x_ia(j+lag)x_ia(j), lags 0..nb−1, averaged over the particles i; samples first.

    The same sums as :func:`mean_power_autocorrelation` of the series moved to the last
    axis, but the particles go through the FFT ``chunk`` at a time and their power
    spectra are accumulated (a scan), so the working set of a step stays in cache
    whatever N: a whole block's spectra (N·d·nfft complex numbers, 25 MB at N = 500)
    would not. The sum over particles is taken in a different order, so the result
    agrees with the unchunked one to round-off (1e-14 relative), not bit for bit.

    Parameters
    ----------
    x : (..., nb, N, d) array
        Per-particle series, samples first (any units u), any leading batch axes.
    chunk : int
        Particles per FFT step.

    Returns
    -------
    (..., d, nb) array, in u²
        The particle-averaged sums over origins (not yet divided by nb − lag).
    """
    nb, n, d = x.shape[-3:]
    nfft = fft_length(nb)
    axis = x.ndim - 2

    def power(part):  # (..., nb, P, d) → Σ_P |FFT_t|², (..., d, nfft//2+1)
        f = jnp.fft.rfft(jnp.moveaxis(part, -3, -1), n=nfft, axis=-1)
        return jnp.sum(f.real**2 + f.imag**2, axis=-3)

    chunk = max(1, min(int(chunk), n))
    steps, rest = divmod(n, chunk)

    def step(total, i):
        return total + power(jax.lax.dynamic_slice_in_dim(x, i * chunk, chunk, axis=axis)), None

    total = jnp.zeros(x.shape[:-3] + (d, nfft // 2 + 1), x.dtype)
    total, _ = jax.lax.scan(step, total, jnp.arange(steps))
    if rest:  # the last n % chunk particles, a static slice (no padded copy of the block)
        total = total + power(jax.lax.slice_in_dim(x, steps * chunk, n, axis=axis))
    return jnp.fft.irfft(total / n, n=nfft, axis=-1)[..., :nb]


def split_blocks(pending, samples, block_size: int):
    """Append streamed samples to the pending ones and cut complete blocks.

    Parameters
    ----------
    pending : (n_pending, N, d) array or None
        Samples left over from earlier calls.
    samples : (n, N, d) array
        New samples.
    block_size : int
        Samples per block, N_Δ.

    Returns
    -------
    blocks : list of (block_size, N, d) arrays
    rest : (n_rest, N, d) array, or None if empty
    """
    x = samples if pending is None else np.concatenate([pending, samples], axis=0)
    n_full = x.shape[0] // block_size
    blocks = [x[b * block_size:(b + 1) * block_size] for b in range(n_full)]
    rest = x[n_full * block_size:]
    return blocks, (rest.copy() if rest.shape[0] else None)


class PoolStatistics(NamedTuple):
    """Mean over a pool's rows and its standard error std(ddof=1)/√n_blocks (same units as the pool)."""

    mean: jnp.ndarray
    error: jnp.ndarray
    n_blocks: int


def padded_row_count(n_rows: int) -> int:
    """Rows a pool of ``n_rows`` is padded to: the next power of two, at least :data:`MIN_PADDED_ROWS`.

    The pool reductions compile one program per padded shape; the ladder keeps a run's block
    count from being a new program (0.2–1.2 s of XLA compilation each) in every run and at
    every point of a sweep, for at most twice the (millisecond) arithmetic.
    """
    return max(MIN_PADDED_ROWS, 1 << max(int(n_rows) - 1, 0).bit_length())


def pad_rows(pool):
    """Pad a pool with zero rows to :func:`padded_row_count` rows; return it and its true row count.

    NumPy and concrete JAX arrays are padded on the host (no XLA program per shape); under a
    JAX transformation the pool is padded with ``jnp.pad``. The reductions below leave the
    padding out with :func:`row_mask`.

    Parameters
    ----------
    pool : (n_rows, ...) array

    Returns
    -------
    padded : (padded_row_count(n_rows), ...) float64 array
    n_rows : int
    """
    if isinstance(pool, jax.core.Tracer):
        n = pool.shape[0]
        width = [(0, padded_row_count(n) - n)] + [(0, 0)] * (pool.ndim - 1)
        return jnp.pad(jnp.asarray(pool, jnp.float64), width), n
    p = np.asarray(pool, np.float64)
    n = p.shape[0]
    padded = np.zeros((padded_row_count(n),) + p.shape[1:])
    padded[:n] = p
    return padded, n


def row_mask(padded, n_rows):
    """Return True for the first ``n_rows`` rows of ``padded``, shaped to broadcast against it."""
    rows = jnp.arange(padded.shape[0]).reshape((-1,) + (1,) * (padded.ndim - 1))
    return rows < n_rows


def masked_mean_error(padded, n_rows):
    """Mean over the first ``n_rows`` rows and its standard error std(ddof=1)/√n_rows (NaN if n_rows < 2).

    The padded form of :func:`pool_mean_error` (traceable; ``n_rows`` may be traced).
    """
    mask = row_mask(padded, n_rows)
    n = jnp.asarray(n_rows, jnp.float64)
    mean = jnp.sum(jnp.where(mask, padded, 0.0), axis=0) / n
    sq = jnp.sum(jnp.where(mask, (padded - mean) ** 2, 0.0), axis=0)
    error = jnp.sqrt(sq / jnp.maximum(n - 1.0, 1.0)) / jnp.sqrt(n)
    return mean, jnp.where(n >= 2.0, error, jnp.nan)


def masked_normalized_mean_error(padded, n_rows):
    """C_vv*(s) and its delta-method error over the first ``n_rows`` rows (see :func:`normalized_vacf`)."""
    mean = jnp.sum(jnp.where(row_mask(padded, n_rows), padded, 0.0), axis=0) / jnp.asarray(n_rows, jnp.float64)
    c = mean / mean[..., :1]
    _, error = masked_mean_error((padded - c * padded[..., :1]) / mean[..., :1], n_rows)
    return c, error


def pool_mean_error(pool) -> PoolStatistics:
    """Mean and standard error over the leading (block) axis of a pool (n_blocks, ...).

    The blocks are treated as independent: true when a block (N_Δ Δ** ≈ 51 s* for the
    paper's protocol) is much longer than the correlation time. With one block the
    error is NaN. The pool is padded to :func:`padded_row_count` rows, so pools of
    nearby block counts share one compiled program.

    Parameters
    ----------
    pool : (n_blocks, ...) array

    Returns
    -------
    PoolStatistics
    """
    padded, n = pad_rows(pool)
    return PoolStatistics(*_masked_mean_error(padded, n), n)


#: one compiled program per padded shape instead of one per primitive (each costs a compilation per process)
_masked_mean_error = _executables.jit(masked_mean_error)
_masked_normalized_mean_error = _executables.jit(masked_normalized_mean_error)


def normalized_vacf(pool) -> PoolStatistics:
    """C_vv*(s) = ⟨v(s)·v(0)⟩/⟨v(0)·v(0)⟩ (paper Eq. 13 normalised) from a pool, with its error.

    The ratio of pooled means; its error uses the delta method on the pool rows,
    δC = (δtrace(s) − C(s) δtrace(0))/trace(0), so the (small) uncertainty of
    the initial value is included. Padded like :func:`pool_mean_error`.

    Parameters
    ----------
    pool : (n_blocks, n_lag) array
        Block estimates of the trace VACF ⟨v(s)·v(0)⟩, in v**².

    Returns
    -------
    PoolStatistics
        C_vv*(s) (dimensionless) and its standard error.
    """
    padded, n = pad_rows(pool)
    return PoolStatistics(*_masked_normalized_mean_error(padded, n), n)
