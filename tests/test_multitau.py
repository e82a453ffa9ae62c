"""Multiple-tau correlator (analysis.multitau) against a brute-force oracle and the block estimate."""
import numpy as np
import pytest
from scipy.signal import lfilter

from analysis.correlation import vacf_pool
from analysis.diffusion import green_kubo, simpson
from analysis.multitau import MultiTauCorrelator, levels_for, multitau_lags, to_uniform_grid


def _oracle(x, p, m, levels, kind):
    """Sums and counts of every multiple-tau lag by brute force on the coarse-grained series."""
    sums, counts = [], []
    for level in range(levels):
        w = m**level
        n = x.shape[0] // w
        y = x[: n * w].reshape((n, w) + x.shape[1:]).mean(axis=1)
        for j in range(0 if level == 0 else p // m, p):
            if n - j <= 0:
                sums.append(np.full(x.shape[-1], np.nan))
                counts.append(0.0)
                continue
            a, b = y[j:], y[: n - j]
            pair = a * b if kind == "product" else (a - b) ** 2
            sums.append(pair.sum(axis=(0, 1)))
            counts.append((n - j) * x.shape[1])
    return np.array(sums), np.array(counts)


@pytest.mark.parametrize("kind", ["product", "square_difference"])
def test_exact_against_oracle_any_chunking(kind):
    rng = np.random.default_rng(11)
    p, m, levels = 8, 2, 4
    x = np.cumsum(rng.normal(size=(203, 5, 3)), axis=0) * 0.1 + rng.normal(size=(203, 5, 3))
    sums, counts = _oracle(x, p, m, levels, kind)
    for cuts in ([203], [1] * 203, [7, 50, 1, 100, 45]):
        acc = MultiTauCorrelator(p, m, levels, kind)
        start = 0
        for c in cuts:
            acc.compute(x[start:start + c])
            start += c
        np.testing.assert_array_equal(acc.counts, counts)
        ok = counts > 0
        np.testing.assert_allclose(acc.correlation[ok], (sums / np.maximum(counts, 1)[:, None])[ok], rtol=1e-12)
    np.testing.assert_array_equal(acc.lags, multitau_lags(p, m, levels))
    assert acc.lags[:p].tolist() == list(range(p)) and np.all(np.diff(acc.lags) > 0)


def test_state_round_trip_and_rows():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(100, 4, 2))
    a = MultiTauCorrelator(8, 2, 3).compute(x[:37])
    b = MultiTauCorrelator.from_state(a.state()).compute(x[37:])
    a.compute(x[37:])
    np.testing.assert_array_equal(a.correlation, b.correlation)
    row = a.take_row()
    assert np.isfinite(row[:8]).all() and a.samples == 0 and np.all(a.counts == 0)
    a.compute(x[:10])
    assert a.counts[0] == 10 * 4
    with pytest.raises(ValueError, match="kind"):
        MultiTauCorrelator(kind="sum")
    with pytest.raises(RuntimeError):
        _ = MultiTauCorrelator().correlation


def test_levels_and_uniform_grid():
    assert levels_for(1023, 16, 2) == 8 and multitau_lags(16, 2, 8)[-1] >= 1023
    assert multitau_lags(16, 2, 7)[-1] < 1023
    lags = multitau_lags(16, 2, 8)
    rows = np.stack([np.exp(-lags / 50.0), lags.astype(float)], axis=-1)[None]
    g = to_uniform_grid(lags, rows, 1024)
    assert g.shape == (1, 1024, 2)
    np.testing.assert_allclose(g[0, :16, 0], np.exp(-np.arange(16) / 50.0), rtol=1e-15)
    np.testing.assert_allclose(g[0, :, 1], np.arange(1024), rtol=1e-12)  # linear: exact
    with pytest.raises(ValueError, match="exceeds"):
        to_uniform_grid(lags, rows, 4000)


def test_ou_diffusion_agrees_with_the_block_estimate():
    """Green–Kubo D of an OU velocity (exact T/γ) from the multi-tau rows and from the block pool."""
    rng = np.random.default_rng(5)
    n, d, dt, T, gamma, nb, nblk = 40, 3, 0.05, 0.5, 1.0, 256, 24
    phi = np.exp(-gamma * dt)
    xi = rng.standard_normal((nb * nblk, n, d)) * np.sqrt(T * (1 - phi**2))
    v = lfilter([1.0], [1.0, -phi], xi, axis=0, zi=(phi * rng.normal(scale=np.sqrt(T), size=(n, d)))[None])[0]
    pool = np.asarray(vacf_pool(v, block_size=nb))
    gk = green_kubo(pool, dt, d)
    acc = MultiTauCorrelator(16, 2, levels_for(nb - 1))
    rows = []
    for b in range(nblk):
        acc.compute(v[b * nb:(b + 1) * nb])
        rows.append(acc.take_row().sum(axis=-1))
    rows = np.array(rows)
    lag = int(gk.whole_lag)
    grid = to_uniform_grid(acc.lags, rows[..., None], nb)[..., 0]
    d_rows = np.asarray(simpson(grid[:, : lag + 1], dt)) / d
    d_mt, e_mt = d_rows.mean(), d_rows.std(ddof=1) / np.sqrt(nblk)
    d_blk, e_blk = float(gk.D_whole), float(gk.D_whole_error)
    exact = T / gamma * (1 - np.exp(-gamma * dt * lag))
    assert abs(d_mt - d_blk) < 3 * np.hypot(e_mt, e_blk) + 0.01 * exact
    assert abs(d_mt - exact) < 4 * e_mt + 0.01 * exact
