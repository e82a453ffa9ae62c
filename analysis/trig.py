"""Cosine and sine of whole turns, cos 2πu and sin 2πu, as plain float64 arithmetic.

XLA:CPU evaluates float64 ``cos`` and ``sin`` one value at a time (25-50 ns each
on the benchmark machine, docs/performance.md), and they were the largest single
cost of a block's analysis: every Fourier factor e^{−ik·r} of the local flow
(Eq. 18) and of the current correlations is made from cos and sin of
θ_a = 2πx_a/L. Written as a reduction and two polynomials, the same values come
out of one fused, vectorised loop at a few ns each.

Method (the classical one of fdlibm's ``__kernel_sin``/``__kernel_cos``,
Sun Microsystems 1993):

* reduction in turns: q = round(4u) is the nearest quarter turn and
  f = u − q/4 is exact (Sterbenz: u and q/4 are within a factor 2 whenever
  q ≠ 0), |f| ≤ 1/8; r = 2πf, |r| ≤ π/4, carries one rounding;
* on |r| ≤ π/4, sin r = r + r³ S(r²) and cos r = 1 − r²/2 + r⁴ C(r²) with
  fdlibm's degree-6 minimax coefficients (absolute error ≤ 2⁻⁵³ on the interval);
* the quadrant q mod 4 picks ±sin r or ±cos r.

The absolute error is a few 10⁻¹⁶ for any |u| < 2⁵⁰, the same as that of
``jnp.cos(2π/L · x)``, whose argument is itself rounded (tests/test_trig.py
holds both to the exact values).
"""
from __future__ import annotations

import jax.numpy as jnp

__all__ = ["sincos_turns"]

_TWO_PI = 6.283185307179586  # 2π rounded to float64

# fdlibm k_sin.c: sin r ≈ r + r³ (S1 + z S2 + ... + z⁵ S6), z = r², |r| ≤ π/4
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
# fdlibm k_cos.c: cos r ≈ 1 − z/2 + z² (C1 + z C2 + ... + z⁵ C6)
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


def sincos_turns(u):
    """Return cos 2πu and sin 2πu of a float64 array u of turns (module docstring).

    Parameters
    ----------
    u : array of float64, any shape; |u| < 2⁵⁰ (a position over the box side, x/L).

    Returns
    -------
    (cos 2πu, sin 2πu), two arrays of u's shape, each within a few 10⁻¹⁶ of the exact value.
    """
    u = jnp.asarray(u, jnp.float64)
    q = jnp.round(4.0 * u)
    r = _TWO_PI * (u - 0.25 * q)
    z = r * r
    sin_r = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    cos_r = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    quadrant = q - 4.0 * jnp.floor(0.25 * q)  # q mod 4, in {0, 1, 2, 3}
    # θ = qπ/2 + r: (cos θ, sin θ) = (cos r, sin r), (−sin r, cos r), (−cos r, −sin r), (sin r, −cos r)
    odd = (quadrant == 1.0) | (quadrant == 3.0)
    cos_abs = jnp.where(odd, sin_r, cos_r)
    sin_abs = jnp.where(odd, cos_r, sin_r)
    cos_theta = jnp.where((quadrant == 1.0) | (quadrant == 2.0), -cos_abs, cos_abs)
    sin_theta = jnp.where(quadrant >= 2.0, -sin_abs, sin_abs)
    return cos_theta, sin_theta
