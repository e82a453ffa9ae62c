"""VACF, Eq. (13), Futrelle–McGinty: FFT = direct, vmap = loop, a known process, streaming."""
import jax
import numpy as np
import pytest
from scipy.signal import lfilter

from analysis.correlation import (
    VACF,
    block_vacf,
    block_vacf_components,
    fft_length,
    normalized_vacf,
    pool_mean_error,
    vacf_direct,
    vacf_direct_components,
    vacf_pool,
)


def ar1_velocities(rng, n_samples, n_particles, d, phi, temperature):
    """Stationary AR(1) (sampled Ornstein–Uhlenbeck) velocities: ⟨v_a(s)v_a(0)⟩ = T φ^lag."""
    xi = rng.standard_normal((n_samples, n_particles, d))
    xi[0] /= np.sqrt(1.0 - phi**2)  # stationary start
    b = np.sqrt(temperature * (1.0 - phi**2))
    return lfilter([b], [1.0, -phi], xi, axis=0)


def test_fft_length_no_wraparound():
    for n in (1, 2, 3, 100, 1024, 1025):
        m = fft_length(n)
        assert m >= 2 * n - 1 and (m & (m - 1)) == 0


@pytest.mark.parametrize("shape", [(200, 7, 3), (150, 5, 2), (33, 4, 3)])
def test_fft_equals_direct(shape):
    rng = np.random.default_rng(1)
    v = rng.normal(size=shape) + 0.3  # nonzero mean: exercises the zero padding
    fft = np.asarray(block_vacf_components(v))
    direct = np.asarray(vacf_direct_components(v))
    assert fft.shape == (shape[0], shape[2])
    np.testing.assert_allclose(fft, direct, rtol=0, atol=1e-12 * np.abs(direct).max())
    np.testing.assert_allclose(np.asarray(block_vacf(v)), np.asarray(vacf_direct(v)),
                               atol=1e-12 * np.abs(direct).max() * shape[2])


@pytest.mark.parametrize("chunk", [1, 3, 8, 19, 64])
def test_particle_chunks_equal_one_transform(chunk):
    # 19 particles: whole chunks plus a remainder, one chunk, or more than N; a batch axis in front
    from analysis.blocks import mean_power_autocorrelation, particle_mean_autocorrelation

    rng = np.random.default_rng(4)
    x = rng.normal(size=(2, 40, 19, 3)) + 0.2
    chunked = np.asarray(particle_mean_autocorrelation(x, chunk=chunk))
    whole = np.asarray(mean_power_autocorrelation(np.moveaxis(x, -3, -1), mean_axes=(-3,)))
    assert chunked.shape == (2, 3, 40)
    np.testing.assert_allclose(chunked, whole, rtol=0, atol=1e-13 * np.abs(whole).max())
    direct = np.asarray(vacf_direct_components(x[1])) * (40 - np.arange(40))[:, None]
    np.testing.assert_allclose(chunked[1].T, direct, rtol=0, atol=1e-12 * np.abs(direct).max())


def test_direct_matches_literal_eq13():
    # Eq. (13) written out as loops, for one small block
    rng = np.random.default_rng(2)
    v = rng.normal(size=(12, 3, 3))
    nb = v.shape[0]
    lit = np.array([
        sum(np.dot(v[j + lag, i], v[j, i]) for i in range(3) for j in range(nb - lag)) / (3 * (nb - lag))
        for lag in range(nb)
    ])
    np.testing.assert_allclose(np.asarray(block_vacf(v)), lit, atol=1e-13)
    np.testing.assert_allclose(np.asarray(vacf_direct(v, max_lag=5)), lit[:6], atol=1e-13)


def test_vmap_over_runs_equals_loop():
    rng = np.random.default_rng(3)
    batch = rng.normal(size=(4, 128, 6, 3))
    vm = np.asarray(jax.vmap(block_vacf)(batch))
    loop = np.stack([np.asarray(block_vacf(b)) for b in batch])
    np.testing.assert_allclose(vm, loop, rtol=0, atol=1e-14)
    # leading axes are also accepted directly
    np.testing.assert_allclose(np.asarray(block_vacf(batch)), loop, atol=1e-14)
    pools = np.asarray(vacf_pool(batch, block_size=32))
    assert pools.shape == (4, 4, 32)
    np.testing.assert_allclose(pools[2], np.asarray(vacf_pool(batch[2], block_size=32)), atol=1e-14)


def test_ou_process_recovered_within_error():
    rng = np.random.default_rng(4)
    T, gamma, dt = 0.5, 1.0, 0.1
    phi = np.exp(-gamma * dt)
    nb, n_blocks, n = 256, 16, 64
    v = ar1_velocities(rng, nb * n_blocks, n, 3, phi, T)
    acc = VACF(block_size=nb, dt=dt).compute(v)
    assert acc.pool.shape == (n_blocks, nb)
    lags = np.array([0, 1, 3, 5, 10, 15, 20, 30])
    exact = 3 * T * phi**lags
    z = (acc.mean[lags] - exact) / acc.error[lags]
    assert np.all(np.abs(z) < 4.0), z
    # normalized C(s) = exp(−γ s)
    c, ce = acc.normalized, acc.normalized_error
    assert c[0] == pytest.approx(1.0) and ce[0] == pytest.approx(0.0, abs=1e-15)
    zc = (c[lags[1:]] - phi ** lags[1:]) / ce[lags[1:]]
    assert np.all(np.abs(zc) < 4.0), zc
    # each diagonal component ≈ T φ^lag
    comp = acc.mean_components
    assert comp.shape == (nb, 3)
    np.testing.assert_allclose(comp[:10], (T * phi ** np.arange(10))[:, None] * np.ones(3), rtol=0.05)


def test_error_bar_is_honest():
    # z-scores of the pooled mean at one lag, over independent data sets, have unit spread
    rng = np.random.default_rng(5)
    T, phi, nb = 1.0, np.exp(-0.2), 64
    zs = []
    for _ in range(40):
        v = ar1_velocities(rng, nb * 8, 8, 3, phi, T)
        s = pool_mean_error(vacf_pool(v, block_size=nb))
        zs.append((float(s.mean[4]) - 3 * T * phi**4) / float(s.error[4]))
    zs = np.array(zs)
    assert 0.6 < zs.std() < 1.5
    assert abs(zs.mean()) < 0.6


def test_streaming_irregular_blocks_equals_stored_array():
    rng = np.random.default_rng(6)
    v = rng.normal(size=(1000, 5, 3))
    acc = VACF(block_size=128, dt=0.05)
    for a, b in [(0, 100), (100, 400), (400, 405), (405, 1000)]:  # engine blocks of any size
        acc.compute(v[a:b])
    assert acc.n_blocks == 7 and acc.pending == 1000 - 7 * 128  # partial final block dropped
    np.testing.assert_allclose(acc.pool, np.asarray(vacf_pool(v, block_size=128)), atol=1e-14)
    np.testing.assert_allclose(acc.time, 0.05 * np.arange(128))
    stats = pool_mean_error(acc.pool)
    np.testing.assert_allclose(acc.mean, stats.mean)
    np.testing.assert_allclose(acc.error, stats.error)
    np.testing.assert_allclose(acc.normalized, np.asarray(normalized_vacf(acc.pool).mean))
    # max_lag keeps only the first lags
    short = VACF(block_size=128, max_lag=20).compute(v)
    np.testing.assert_allclose(short.pool, acc.pool[:, :21], atol=1e-14)
    assert repr(acc).startswith("VACF(")


def test_empty_and_bad_input():
    acc = VACF(block_size=16)
    with pytest.raises(RuntimeError):
        _ = acc.pool
    with pytest.raises(ValueError):
        acc.compute(np.zeros((4, 3)))
    acc.compute(np.zeros((10, 2, 3)))
    with pytest.raises(ValueError):
        acc.compute(np.zeros((10, 3, 3)))  # particle number changed
    with pytest.raises(ValueError):
        vacf_pool(np.zeros((10, 2, 3)), block_size=16)
    one = pool_mean_error(np.ones((1, 5)))
    assert np.all(np.isnan(np.asarray(one.error)))


def test_state_round_trip_resumes_mid_block():
    rng = np.random.default_rng(7)
    v = rng.normal(size=(700, 4, 3))
    whole = VACF(block_size=100, dt=0.1).compute(v)
    part = VACF(block_size=100, dt=0.1).compute(v[:250])
    st = part.state()
    assert st["pool_components"].shape == (2, 100, 3) and st["pending"].shape == (50, 4, 3)
    resumed = VACF.from_state(st).compute(v[250:])
    np.testing.assert_allclose(resumed.pool, whole.pool, atol=1e-14)
    assert resumed.pending == whole.pending == 0
    # a pool alone (what `analyze` reads back) reproduces the statistics
    again = VACF.from_state({k: st[k] for k in ("block_size", "dt", "n_lag", "pool_components")})
    np.testing.assert_allclose(again.normalized, part.normalized)
    empty = VACF(block_size=10).state()
    assert empty["pool_components"].shape[0] == 0


def test_green_kubo_method_returns_numpy():
    rng = np.random.default_rng(8)
    v = ar1_velocities(rng, 64 * 6, 10, 3, np.exp(-0.3), 1.0)
    acc = VACF(block_size=64, dt=0.3).compute(v)
    gk = acc.green_kubo(3)
    assert isinstance(gk.running, np.ndarray) and gk.running.shape == (64,)
    assert isinstance(gk.D_whole, np.ndarray) and int(gk.n_blocks) == 6
    assert float(gk.D_truncated) <= float(gk.running.max())


def test_compute_reset_starts_over():
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(8, 5, 3)), rng.normal(size=(8, 5, 3))
    acc = VACF(block_size=8).compute(a).compute(b)
    assert acc.n_blocks == 2
    acc.compute(b, reset=True)
    np.testing.assert_array_equal(acc.pool, VACF(block_size=8).compute(b).pool)
    with pytest.raises(RuntimeError):
        _ = VACF(block_size=8).pool  # no block yet: the property raises


def test_block_tools_import_one_way():
    """analysis.blocks imports neither correlation nor diffusion; diffusion not correlation."""
    import ast
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1] / "analysis"

    def imports(name):
        tree = ast.parse((root / f"{name}.py").read_text())
        return {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}

    assert not imports("blocks") & {"correlation", "diffusion"}
    assert "correlation" not in imports("diffusion")
