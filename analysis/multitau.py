"""Multiple-tau correlator: time correlations with memory O(N × levels × p), streamed in chunks.

The block estimate of the VACF (paper Sec. II, Eq. 13; :mod:`analysis.correlation`)
keeps N_Δ = 1024 samples of every particle: 24 GiB per field at N = 10⁶. The
multiple-tau correlator (Ramírez, Sinha, Gillan & Mareschal, J. Chem. Phys. 133,
154103 (2010), Sec. II B) keeps only p values per level of a hierarchy of
coarse-grained series and gives the correlation on a quasi-logarithmic lag grid:

* level 0 is the series itself, x₀(k) = x(k); level l+1 averages m consecutive
  level-l values, x_{l+1}(k) = (1/m)Σ_{i<m} x_l(mk + i), i.e. means over aligned
  windows of m^{l+1} samples;
* at level 0 the lags j = 0 … p−1 (samples) are correlated exactly, with every
  origin; at level l ≥ 1 the lags j·m^l, j = p/m … p−1, are correlated on the
  level-l series (so no lag is counted twice);
* ``kind='product'``: C(τ) = ⟨x_a(k+j) x_a(k)⟩ per component a, averaged over the
  particles and all origins (the VACF components for x = v);
  ``kind='square_difference'``: ⟨(x_a(k+j) − x_a(k))²⟩ (the MSD components for x = q).

Level 0 is exact; at level l the window average smooths the function over m^l
samples, a relative error of order (m^l Δ / τ_c)² for a correlation time τ_c:
small where the lag j·m^l ≥ (p/m)·m^l is much longer than the window (Ramírez et
al., Sec. III). Memory per particle and component: levels × (p − 1 + m) doubles
(:meth:`MultiTauCorrelator.bytes_per_particle`).

:class:`MultiTauCorrelator` is a streaming accumulator: ``compute(chunk)`` adds
samples of any chunk length (the result does not depend on how the series is
cut); :meth:`MultiTauCorrelator.take_row` returns the correlation accumulated
since the last row and starts a new one (the registers carry on), which gives a
pool of rows for error bars like the block estimate's; :func:`to_uniform_grid`
interpolates rows onto the block estimate's lags 0 … n−1.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["MultiTauCorrelator", "multitau_lags", "levels_for", "to_uniform_grid"]

KINDS = ("product", "square_difference")


def multitau_lags(p: int = 16, m: int = 2, levels: int = 8) -> np.ndarray:
    """Return the lags (in samples) of the multiple-tau grid, increasing: (n_lag,) int.

    Level 0: 0 … p−1; level l ≥ 1: j·m^l for j = p/m … p−1.
    """
    out = list(range(p))
    for level in range(1, levels):
        out += [j * m**level for j in range(p // m, p)]
    return np.asarray(out, np.int64)


def levels_for(max_lag: int, p: int = 16, m: int = 2) -> int:
    """Fewest levels whose grid reaches ``max_lag`` samples: (p−1)·m^(levels−1) ≥ max_lag."""
    if max_lag <= p - 1:
        return 1
    return 1 + math.ceil(math.log(max_lag / (p - 1), m) - 1e-12)


class MultiTauCorrelator:
    """Streaming multiple-tau correlator of a (samples, N, d) series (Ramírez et al. 2010).

    Parameters
    ----------
    p : int
        Lags per level (even, ≥ 2·m); the paper's choice p = 16 is the default.
    m : int
        Averaging factor between levels (2).
    levels : int
        Number of levels; the largest lag is (p−1)·m^(levels−1) samples.
    kind : str
        'product' (correlation function) or 'square_difference' (mean square
        displacement, for x = unwrapped positions).

    Attributes
    ----------
    lags : (n_lag,) lags in samples (:func:`multitau_lags`).
    """

    def __init__(self, p: int = 16, m: int = 2, levels: int = 8, kind: str = "product"):
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        if m < 2 or p < 2 * m or p % m:
            raise ValueError(f"need m ≥ 2 and p a multiple of m with p ≥ 2m; got p={p}, m={m}")
        if levels < 1:
            raise ValueError(f"levels must be ≥ 1, got {levels}")
        self.p, self.m, self.levels, self.kind = int(p), int(m), int(levels), kind
        self.lags = multitau_lags(self.p, self.m, self.levels)
        self._reg = [None] * self.levels    # last ≤ p−1 values of each level, (r, N, d)
        self._carry = [None] * self.levels  # < m values waiting to be averaged into the next level
        self._sums = None                   # (levels, p, d) pair sums since the last row
        self._counts = np.zeros((self.levels, self.p), np.float64)  # pairs (origins × particles)
        self.samples = 0                    # samples fed since the last row

    # ------------------------------------------------------------------ feeding
    def _pair(self, a, b):
        if self.kind == "product":
            return np.einsum("knd,knd->d", a, b)
        diff = a - b
        return np.einsum("knd,knd->d", diff, diff)

    def _feed(self, level: int, y: np.ndarray) -> None:
        p, m = self.p, self.m
        reg = self._reg[level]
        full = y if reg is None else np.concatenate([reg, y], axis=0)
        r, c, n = full.shape[0] - y.shape[0], y.shape[0], y.shape[1]
        for j in range(0 if level == 0 else p // m, p):
            lo = max(r, j)  # new values k = lo … r+c−1 pair with k − j ≥ 0
            if lo >= r + c:
                continue
            self._sums[level, j] += self._pair(full[lo:r + c], full[lo - j:r + c - j])
            self._counts[level, j] += (r + c - lo) * n
        self._reg[level] = full[-(p - 1):].copy()
        if level + 1 < self.levels:
            carry = self._carry[level]
            buf = y if carry is None else np.concatenate([carry, y], axis=0)
            k = buf.shape[0] // m
            self._carry[level] = buf[k * m:].copy() if buf.shape[0] > k * m else None
            if k:
                self._feed(level + 1, buf[:k * m].reshape((k, m) + buf.shape[1:]).mean(axis=1))

    def compute(self, x, reset: bool = False) -> "MultiTauCorrelator":
        """Add samples x (c, N, d) (any c ≥ 1; units u), Δ apart; returns self.

        Accumulates (a run arrives chunk by chunk); ``reset=True`` drops
        everything first (registers and sums).
        """
        x = np.asarray(x, np.float64)
        if x.ndim != 3:
            raise ValueError(f"samples must be (c, N, d), got shape {x.shape}")
        if reset:
            self.__init__(self.p, self.m, self.levels, self.kind)
        if self._sums is None:
            self._sums = np.zeros((self.levels, self.p, x.shape[-1]), np.float64)
        elif self._reg[0] is not None and self._reg[0].shape[1:] != x.shape[1:]:
            raise ValueError("particle number / dimension changed between chunks")
        if x.shape[0]:
            self._feed(0, x)
            self.samples += x.shape[0]
        return self

    # ------------------------------------------------------------------ results
    def _flat(self, a):
        # (levels, p, ...) → (n_lag, ...) in the order of self.lags
        parts = [a[0]] + [a[level, self.p // self.m:] for level in range(1, self.levels)]
        return np.concatenate(parts, axis=0)

    @property
    def counts(self) -> np.ndarray:
        """(n_lag,) pairs (origins × particles) behind each lag since the last row."""
        return self._flat(self._counts)

    @property
    def correlation(self) -> np.ndarray:
        """(n_lag, d) correlation per component since the last row (NaN where no pair yet), u²."""
        if self._sums is None:
            raise RuntimeError("no samples yet: compute() first")
        with np.errstate(invalid="ignore", divide="ignore"):
            return self._flat(self._sums) / self.counts[:, None]

    def take_row(self) -> np.ndarray:
        """Return the (n_lag, d) :attr:`correlation` since the last row, and start a new row.

        The registers carry on, so origins of the next row pair with values of
        this one (rows of long stretches are nearly independent, as blocks are).
        """
        row = self.correlation
        self._sums[...] = 0.0
        self._counts[...] = 0.0
        self.samples = 0
        return row

    def bytes_per_particle(self, dimension: int = 3) -> int:
        """Memory of the correlator's state per particle: levels × (p − 1 + m) × d doubles."""
        return 8 * self.levels * (self.p - 1 + self.m) * dimension

    # ------------------------------------------------------------------ persistence
    def state(self) -> dict:
        """Return the settings, registers, carries and sums as NumPy arrays (for checkpoints)."""
        d = 0 if self._sums is None else self._sums.shape[-1]
        out = {"p": self.p, "m": self.m, "levels": self.levels, "kind": self.kind,
               "samples": self.samples, "counts": self._counts.copy(),
               "sums": np.zeros((self.levels, self.p, d)) if self._sums is None else self._sums.copy()}
        for level in range(self.levels):
            for name, arr in (("reg", self._reg[level]), ("carry", self._carry[level])):
                out[f"{name}{level}"] = np.zeros((0, 0, d)) if arr is None else arr
        return out

    @classmethod
    def from_state(cls, state: dict) -> "MultiTauCorrelator":
        """Rebuild from :meth:`state`."""
        kind = state["kind"]
        kind = kind.decode() if isinstance(kind, bytes) else str(kind)
        obj = cls(int(state["p"]), int(state["m"]), int(state["levels"]), kind)
        obj.samples = int(state["samples"])
        obj._counts = np.asarray(state["counts"], np.float64).copy()
        sums = np.asarray(state["sums"], np.float64)
        obj._sums = sums.copy() if sums.shape[-1] else None
        for level in range(obj.levels):
            for name, store in (("reg", obj._reg), ("carry", obj._carry)):
                arr = np.asarray(state[f"{name}{level}"], np.float64)
                store[level] = arr.copy() if arr.shape[0] else None
        return obj


def to_uniform_grid(lags, rows, n_lag: int) -> np.ndarray:
    """Interpolate multiple-tau rows onto the lags 0 … n_lag−1 (samples), linearly.

    Parameters
    ----------
    lags : (n_mt,) increasing lags in samples (:attr:`MultiTauCorrelator.lags`).
    rows : (..., n_mt, d) correlations on those lags (components last).
    n_lag : int
        Lags wanted (the block estimate's N_Δ); must not exceed lags[-1] + 1.

    Returns
    -------
    (..., n_lag, d): exact at the level-0 lags 0 … p−1 and at every multiple-tau
    lag, linear in between. Lags with no pair yet (NaN) are skipped; past the
    last finite lag the last value is carried (np.interp).
    """
    lags = np.asarray(lags, np.float64)
    if n_lag - 1 > lags[-1]:
        raise ValueError(f"n_lag = {n_lag} exceeds the multiple-tau grid (largest lag {int(lags[-1])})")
    r = np.asarray(rows, np.float64)
    grid = np.arange(n_lag, dtype=np.float64)
    moved = np.moveaxis(r, -2, -1)  # (..., d, n_mt)
    flat = moved.reshape(-1, lags.shape[0])
    def one(y):
        ok = np.isfinite(y)  # lags without pairs yet (the first row's top level) are skipped
        return np.interp(grid, lags[ok], y[ok]) if ok.any() else np.full(n_lag, np.nan)

    out = np.stack([one(y) for y in flat]).reshape(moved.shape[:-1] + (n_lag,))
    return np.moveaxis(out, -1, -2)
