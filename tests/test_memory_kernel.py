"""Tests of analysis.memory_kernel (paper Eqs. 15–16, Appendix B)."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, optimize, stats

from analysis import memory_kernel as mk

DELTA = math.sqrt(2) / (16 * math.sqrt(math.pi))  # the paper's sampling interval Δ**
S_GRID = DELTA * np.arange(64)

# (m, l): overdamped enhanced (M0 < 0), overdamped M0 > 0, degenerate, oscillating, Enskog.
KERNELS = [(-0.5, 1.5), (0.1, 2.0), (0.25 * (1 - 0.4) ** 2, 0.4), (1.5, 0.8), (0.0, 3.0), (0.0, 1.0)]


def paper_eq16(s, omega, gp, gm):
    return (gm - 1) / (gm - gp) * np.exp(-gp * omega * s) + (gp - 1) / (gp - gm) * np.exp(-gm * omega * s)


@pytest.mark.parametrize("m,l", KERNELS)
def test_initial_value_and_slope(m, l):
    omega = 3.7

    def c(t):
        return mk.vacf_model_from_kernel(t, omega, m, l)

    np.testing.assert_allclose(c(0.0), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(jax.grad(c)(0.0), -omega, rtol=1e-13)
    gp, gm = mk.gammas_from_kernel(m, l)
    np.testing.assert_allclose(mk.vacf_model(S_GRID, omega, gp, gm), mk.vacf_model_from_kernel(S_GRID, omega, m, l),
                               atol=1e-15)


def test_matches_printed_eq16_and_gamma_algebra():
    omega, m, l = 5.0, -0.5, 1.5
    gp, gm = mk.gammas_from_kernel(m, l)
    np.testing.assert_allclose([complex(gp), complex(gm)], [2.0, 0.5], atol=1e-15)
    np.testing.assert_allclose(mk.vacf_model(S_GRID, omega, gp, gm), paper_eq16(S_GRID, omega, 2.0, 0.5), atol=1e-15)
    # Random kernels: γ± solve γ² − (1 + l)γ + (l + m) = 0, and the round trip.
    rng = np.random.default_rng(3)
    ms, ls = rng.uniform(-1, 2, 50), rng.uniform(0.05, 4, 50)
    gp, gm = mk.gammas_from_kernel(ms, ls)
    for g in (gp, gm):
        np.testing.assert_allclose(np.abs(g**2 - (1 + ls) * g + (ls + ms)), 0, atol=1e-13)
    m_back, l_back = mk.kernel_from_gammas(gp, gm)
    np.testing.assert_allclose(m_back, ms, atol=1e-13)
    np.testing.assert_allclose(l_back, ls, atol=1e-13)
    real = np.asarray(ms) < (1 - np.asarray(ls)) ** 2 / 4
    x = 2.3 * S_GRID[None, :]
    np.testing.assert_allclose(
        np.asarray(mk.vacf_model(S_GRID[None, :], 2.3, gp[:, None], gm[:, None]))[real],
        paper_eq16(S_GRID[None, :], 2.3, np.real(gp)[real][:, None], np.real(gm)[real][:, None]),
        atol=1e-11,
    )
    # The complex branch equals Eq. (16) evaluated in complex arithmetic.
    z = paper_eq16(S_GRID[None, :], 2.3, np.asarray(gp)[~real][:, None], np.asarray(gm)[~real][:, None])
    np.testing.assert_allclose(np.asarray(mk.vacf_model(S_GRID[None, :], 2.3, gp[:, None], gm[:, None]))[~real], z.real,
                               atol=1e-12)
    assert np.abs(z.imag).max() < 1e-12 and x.shape == (1, 64)


def test_enskog_limit():
    s = np.linspace(0, 3, 200)
    for l in (0.3, 1.0, 2.5):
        np.testing.assert_allclose(mk.vacf_model_from_kernel(s, 4.0, 0.0, l), np.exp(-4.0 * s), rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("m,l", KERNELS)
def test_integral_closed_form(m, l):
    omega = 2.1
    gp, gm = mk.gammas_from_kernel(m, l)
    numeric, _ = integrate.quad(lambda t: float(mk.vacf_model_from_kernel(t, omega, m, l)), 0, np.inf,
                                epsabs=1e-13, epsrel=1e-12, limit=400)
    np.testing.assert_allclose(mk.model_integral_from_kernel(omega, m, l), numeric, rtol=1e-9)
    np.testing.assert_allclose(mk.model_integral(omega, gp, gm), numeric, rtol=1e-9)


@pytest.mark.parametrize("m,l", KERNELS)
def test_solves_eq15(m, l):
    """C' + ω₁C + ∫₀^s M(s − s')C(s')ds' = 0 with M = M(0)e^{−λs} (Simpson convolution)."""
    omega = 3.0
    m0, lam = m * omega**2, l * omega

    def c(t):
        return mk.vacf_model_from_kernel(t, omega, m, l)

    for s in (0.1, 0.5, 1.3, 2.7):
        grid = np.linspace(0.0, s, 2001)
        memory = integrate.simpson(np.asarray(mk.memory_function(s - grid, m0, lam) * c(grid)), x=grid)
        residual = float(jax.grad(c)(s)) + omega * float(c(s)) + memory
        assert abs(residual) < 1e-9 * max(1.0, abs(m0))


def test_branches_are_continuous_and_differentiable():
    omega, l = 2.0, 0.6
    m_crit = (1 - l) ** 2 / 4
    s = np.linspace(0, 6, 121)
    values = [np.asarray(mk.vacf_model_from_kernel(s, omega, m_crit + e, l)) for e in (-1e-9, 0.0, 1e-9)]
    np.testing.assert_allclose(values[0], values[1], atol=1e-9)
    np.testing.assert_allclose(values[2], values[1], atol=1e-9)
    # Critical damping: C = e^{−hx}(1 + (h − 1)x).
    h = (1 + l) / 2
    np.testing.assert_allclose(values[1], np.exp(-h * omega * s) * (1 + (h - 1) * omega * s), atol=1e-14)
    grad = jax.jacfwd(lambda p: mk.vacf_model_from_kernel(s, omega, p[0], p[1]))(jnp.array([m_crit, l]))
    assert np.all(np.isfinite(np.asarray(grad)))
    # Oscillating case is a real damped cosine.
    c = np.asarray(mk.vacf_model_from_kernel(s, omega, 2.0, 0.5))
    assert c.dtype == np.float64 and c.min() < 0


def test_truncation_mask():
    c = jnp.array([[1.0, 0.5, 0.1, 0.02, 0.017, 0.03, 0.01], [1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4]])
    mask = np.asarray(mk.truncation_mask(c))
    np.testing.assert_array_equal(mask[0], [1, 1, 1, 1, 0, 0, 0])  # e^{-4} = 0.0183
    assert mask[1].all()
    np.testing.assert_array_equal(np.asarray(mk.truncation_mask(c, -1.0))[0], [1, 1, 0, 0, 0, 0, 0])


# ------------------------------------------------------------------ fitting

TRUE_M, TRUE_L, TRUE_OMEGA, NOISE = -0.5, 1.5, 5.0, 1e-3
TRUTH = dict(
    memory_amplitude=TRUE_M * TRUE_OMEGA**2,
    memory_decay_rate=TRUE_L * TRUE_OMEGA,
    integral=TRUE_L / (TRUE_OMEGA * (TRUE_L + TRUE_M)),
    gamma_plus=2.0,
    gamma_minus=0.5,
)
N_CURVES = 100


def synthetic(noise_cov=None, seed=2024, n=N_CURVES):
    clean = np.asarray(mk.vacf_model_from_kernel(S_GRID, TRUE_OMEGA, TRUE_M, TRUE_L))
    rng = np.random.default_rng(seed)
    if noise_cov is None:
        noise = NOISE * rng.standard_normal((n, S_GRID.size))
    else:
        noise = rng.multivariate_normal(np.zeros(S_GRID.size), noise_cov, size=n)
    curves = clean + noise
    curves[:, 0] = 1.0  # normalized by C(0)
    return curves


#: Probability that a Gaussian estimate lies within 1σ of the truth.
ONE_SIGMA_PROBABILITY = stats.norm.cdf(1) - stats.norm.cdf(-1)


def binomial_band(n, p=ONE_SIGMA_PROBABILITY, level=0.999):
    """Two-sided acceptance band for the count of 1σ hits out of n."""
    lo, hi = stats.binom.interval(level, n, p)
    return lo, hi


def assert_coverage(fit, names=TRUTH):
    lo, hi = binomial_band(N_CURVES)
    for name in names:
        value, err = np.asarray(getattr(fit, name)), np.asarray(getattr(fit, name + "_err"))
        hits = int(np.sum(np.abs(value - TRUTH[name]) < err))
        assert lo <= hits <= hi, (name, hits, (lo, hi))
        # Unbiased within the statistics of the batch.
        assert abs(value.mean() - TRUTH[name]) < 4 * value.std() / math.sqrt(N_CURVES)


@pytest.fixture(scope="module")
def white_fit():
    curves = synthetic()
    return curves, mk.fit_memory_kernel(S_GRID, curves, TRUE_OMEGA, sigma=NOISE)


def test_recovery_and_coverage_white_noise(white_fit):
    curves, fit = white_fit
    assert fit.gamma_plus.shape == (N_CURVES,)
    assert bool(np.all(np.asarray(fit.converged)))
    assert np.all(np.asarray(fit.gamma_imag) == 0)
    assert_coverage(fit)
    # χ²/dof ≈ 1 for correct σ: mean over the batch within 4 standard errors.
    red = np.asarray(fit.chi2 / fit.dof)
    dof = float(np.asarray(fit.dof).mean())
    assert abs(red.mean() - 1) < 4 * math.sqrt(2 / dof) / math.sqrt(N_CURVES)
    # Error bars agree with the scatter of the estimates.
    for name in TRUTH:
        v, e = np.asarray(getattr(fit, name)), np.asarray(getattr(fit, name + "_err"))
        assert 0.8 < v.std() / e.mean() < 1.2, name
    # ∫C error: propagated from the (a, b) covariance, ω₁∫C = e^{a−b}.
    a_minus_b_sd = np.sqrt(fit.param_cov[:, 0, 0] + fit.param_cov[:, 1, 1] - 2 * fit.param_cov[:, 0, 1])
    np.testing.assert_allclose(fit.integral_err, fit.integral * a_minus_b_sd, rtol=1e-10)


def test_unknown_sigma_scaled_by_chi2():
    curves = synthetic(seed=99)
    fit = mk.fit_memory_kernel(S_GRID, curves, TRUE_OMEGA)
    assert_coverage(fit)
    known = mk.fit_memory_kernel(S_GRID, curves, TRUE_OMEGA, sigma=NOISE)
    np.testing.assert_allclose(fit.integral, known.integral, rtol=1e-7)
    ratio = np.asarray(fit.integral_err / known.integral_err) ** 2
    np.testing.assert_allclose(ratio, np.asarray(known.chi2 / known.dof), rtol=1e-5)


def test_correlated_noise_with_covariance():
    """Ornstein–Uhlenbeck-correlated noise (τ = 4Δ**), fitted with its covariance (GLS)."""
    tau = 4 * DELTA
    cov = NOISE**2 * np.exp(-np.abs(S_GRID[:, None] - S_GRID[None, :]) / tau)
    curves = synthetic(cov, seed=7)
    fit = mk.fit_memory_kernel(S_GRID, curves, TRUE_OMEGA, covariance=cov)
    assert bool(np.all(np.asarray(fit.converged)))
    assert_coverage(fit)
    # Ignoring the correlation understates the error of ∫C.
    naive = mk.fit_memory_kernel(S_GRID, curves, TRUE_OMEGA, sigma=NOISE)
    assert float(np.mean(naive.integral_err)) < 0.7 * float(np.mean(fit.integral_err))


def test_batch_equals_loop(white_fit):
    curves, fit = white_fit
    for i in range(4):
        single = mk.fit_memory_kernel(S_GRID, curves[i], TRUE_OMEGA, sigma=NOISE)
        for name in ("memory_amplitude", "memory_decay_rate", "integral", "integral_err", "chi2"):
            np.testing.assert_allclose(getattr(single, name), getattr(fit, name)[i], rtol=1e-10)
    # Batch shape (4, 25) and per-curve ω₁ (same B = 100: no new compilation).
    omega = np.full((4, 25), TRUE_OMEGA)
    shaped = mk.fit_memory_kernel(S_GRID, curves.reshape(4, 25, -1), omega, sigma=NOISE)
    assert shaped.integral.shape == (4, 25) and shaped.param_cov.shape == (4, 25, 2, 2)
    np.testing.assert_allclose(np.asarray(shaped.integral).ravel(), np.asarray(fit.integral), rtol=1e-12)


def test_against_scipy_least_squares(white_fit):
    curves, fit = white_fit
    for i in range(3):
        mask = np.asarray(mk.truncation_mask(curves[i])) & (S_GRID > 0)

        def residual(p, curve=curves[i], mask=mask):
            model = mk.vacf_model_from_kernel(S_GRID, TRUE_OMEGA, math.exp(p[1]) - math.exp(p[0]), math.exp(p[0]))
            return (np.asarray(model) - curve)[mask] / NOISE

        ls = optimize.least_squares(residual, x0=[0.0, 0.0], xtol=1e-15, ftol=1e-15, gtol=1e-15)
        cov = np.linalg.inv(ls.jac.T @ ls.jac)
        np.testing.assert_allclose([fit.log_l[i], fit.log_lm[i]], ls.x, atol=1e-6 * np.sqrt(np.diag(cov)).max() + 1e-9)
        np.testing.assert_allclose(fit.param_cov[i], cov, rtol=1e-5)


def test_enskog_curve():
    """Exact Enskog data: ∫C = 1/ω₁, M(0) = 0, and the one mode with weight decays at ω₁.

    With M(0) = 0, λ is not identifiable: the fit may slide along a = b, and then λ/ω₁
    is the other root of Eq. (16), γ₊ or γ₋ depending on whether λ > ω₁. So the test
    asks that one of γ± be 1, not which (where the fit stops along a = b depends on
    round-off of the machine's XLA code). Once the fit is exact to round-off it stops
    (EXACT_FIT_LOSS_RATIO): before that rule it slid on, on some machines to λ ≈ 10¹⁶ ω₁.
    """
    s = S_GRID
    fit = mk.fit_memory_kernel(s, np.exp(-3.0 * s)[None, :], 3.0, sigma=NOISE)
    np.testing.assert_allclose(fit.integral, 1 / 3.0, rtol=1e-8)
    assert abs(float(fit.memory_amplitude[0])) < 1e-8 * 3.0**2
    # exact to round-off, the fit stops there instead of sliding along a = b for all its steps
    assert int(fit.iterations[0]) < 60
    roots = np.array([float(fit.gamma_plus[0]), float(fit.gamma_minus[0])])
    assert np.min(np.abs(roots - 1.0)) < 1e-8, roots
    assert float(fit.chi2[0]) < 1e-12


def test_mask_and_class_front_end(white_fit):
    curves, fit = white_fit
    front = mk.MemoryKernel().compute(S_GRID, curves, TRUE_OMEGA, sigma=NOISE)
    assert isinstance(front.integral, np.ndarray)
    np.testing.assert_allclose(front.integral, np.asarray(fit.integral), rtol=1e-12)
    # NaN tails and zero σ are ignored.
    bad = curves.copy()
    mask = np.asarray(mk.truncation_mask(bad))
    bad[~mask] = np.nan
    sig = np.where(mask, NOISE, 0.0)
    again = mk.fit_memory_kernel(S_GRID, bad, TRUE_OMEGA, sigma=sig, mask=mask)
    np.testing.assert_allclose(again.integral, np.asarray(fit.integral), rtol=1e-12)


def test_exported_program_is_stored_and_reused(tmp_path, monkeypatch):
    """analysis._exported: the serialized traced program gives the direct call's numbers."""
    pytest.importorskip("flatbuffers")
    import functools

    from analysis import _exported

    MemoryKernelFit = mk.MemoryKernelFit

    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(_exported, "_memo", {})

    @functools.partial(jax.jit, static_argnames=("k",))
    def f(x, y, k):
        return MemoryKernelFit(*([jnp.sum(x * y) * k] * len(MemoryKernelFit._fields)))

    x, y = np.arange(5.0), np.linspace(0, 1, 5)
    first = _exported.call(f, (x, y), {"k": 3}, "test_f")
    files = list((tmp_path / "exported").glob("test_f-*.bin"))
    assert len(files) == 1
    _exported._memo.clear()
    again = _exported.call(f, (x, y), {"k": 3}, "test_f")  # read back from disk
    assert isinstance(again, MemoryKernelFit)
    np.testing.assert_allclose(again.integral, 3 * np.sum(x * y), rtol=1e-15)
    np.testing.assert_array_equal(first.integral, again.integral)
    _exported.call(f, (x, y), {"k": 4}, "test_f")  # another static argument: another program
    assert len(list((tmp_path / "exported").glob("test_f-*.bin"))) == 2
