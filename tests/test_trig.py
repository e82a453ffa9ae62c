"""cos 2πu and sin 2πu of analysis.trig against exact values."""
import mpmath
import numpy as np

from analysis.trig import sincos_turns


def _exact(u):
    mpmath.mp.dps = 40
    c = np.array([float(mpmath.cos(2 * mpmath.pi * mpmath.mpf(float(x)))) for x in u])
    s = np.array([float(mpmath.sin(2 * mpmath.pi * mpmath.mpf(float(x)))) for x in u])
    return c, s


def test_sincos_turns_is_exact_to_a_few_ulp_over_every_quadrant():
    rng = np.random.default_rng(5)
    quarter = np.arange(-8, 9) / 4.0
    u = np.concatenate([
        rng.uniform(0.0, 1.0, 4000),             # wrapped positions x/L
        rng.uniform(-300.0, 300.0, 2000),        # far unwrapped
        quarter, np.nextafter(quarter, 9.0), np.nextafter(quarter, -9.0),  # quadrant edges
        quarter + 0.125, quarter - 0.125,        # reduction edges |f| = 1/8
        [0.0, -0.0, 1e-300, 2.0**-40, 1e6 + 0.3],
    ])
    c, s = (np.asarray(x) for x in sincos_turns(u))
    c_exact, s_exact = _exact(u)
    # the float64 input u is exact; the bound is a few ulp of 1 (one rounding of
    # r = 2π f, the polynomials' 2^-53, the final additions)
    assert np.abs(c - c_exact).max() <= 4e-16
    assert np.abs(s - s_exact).max() <= 4e-16
    # exact where the answer is exact
    np.testing.assert_array_equal(np.asarray(sincos_turns(quarter)[0]), np.round(np.cos(2 * np.pi * quarter)))


def test_sincos_turns_keeps_shape_and_matches_numpy():
    u = np.random.default_rng(2).uniform(-3, 3, (4, 5, 6))
    c, s = sincos_turns(u)
    assert c.shape == s.shape == u.shape
    # NumPy rounds its argument 2πu first: a few ulp of |2πu| <= 6π apart at most
    atol = 4 * np.finfo(float).eps * 6 * np.pi
    np.testing.assert_allclose(np.asarray(c), np.cos(2 * np.pi * u), rtol=0, atol=atol)
    np.testing.assert_allclose(np.asarray(s), np.sin(2 * np.pi * u), rtol=0, atol=atol)
