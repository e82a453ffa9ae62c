"""Velocities relative to the local flow (paper Sec. III) and a shear-mode diagnostic.

Units: positions in ℓ, wrapped into [0, L)^d; box side L in ℓ; velocities in v**.
Every function takes one sample (N, d) or many (..., nb, N, d) (vectorised over
the leading axes) and returns arrays of the velocity's shape.

Two ways to define the local flow u(r) and the relative velocity v_i − u(r_i),
used for T** and the VACF in Figs. 9–11:

(a) Cell method, :func:`cell_relative_velocity`: the box is cut into m^d
    subcells (paper: m = 3); u is the instantaneous mean velocity of the
    particles in the subcell (the particle itself included). A particle alone in
    its cell gets relative velocity 0. Expected thermal loss: about m^d·d of the
    N·d degrees of freedom, i.e. T drops by a factor ≈ 1 − m^d/N for uncorrelated
    velocities (the paper's finite-size effect at N = 108).

(b) Fourier method, Eqs. (17)–(18), :func:`fourier_flow`: u is the sum of the
    smallest Fourier components compatible with the box, k = ±(2π/L)ê_a.

    Normalisation of Eq. (18). Write the flow as u(r) = Σ_{k∈±K} û(k)e^{ik·r},
    ±K = the 2d vectors ±(2π/L)ê_a. For a field v(r) sampled by N particles spread
    uniformly, Σ_i v(r_i)e^{−ik·r_i} ≈ (N/V)∫v(r)e^{−ik·r}dr = N v̂(k), so
    û(k) = (1/N)Σ_i v_i e^{−ik·r_i} when both k and −k are summed. Since
    û(−k) = û(k)* for real velocities, the pair sums to 2Re[û(k)e^{ik·r}]:
    summing over *half* the ±k pairs (one k per pair) the coefficient is
    2/N — the paper's 2/(N+1), its N+1 being our N (the total particle
    number) — and one takes the real part:

        u(r_j) = (1/N)Σ_i v_i + Σ_{k∈K₊} Re[(2/N) Σ_i v_i e^{−ik·r_i} e^{ik·r_j}]
               = (1/N)Σ_i v_i [1 + 2Σ_{k∈K₊} cos k·(r_j − r_i)].

    Check: v_x = A sin(2πy/L) → û(k_y) = A/(2i), and 2Re[A/(2i)·e^{ik_y y}] =
    A sin(2πy/L): the shear wave is reproduced in amplitude (exactly on a
    lattice, up to O(1/√N) sampling noise for random positions).
    The k = 0 term (the mean velocity, weight 1/N, not 2/N) is outside Eq. (17)'s
    |k| ≥ 2π/L but is included by default (``include_uniform=True``): with the
    engine's zero total momentum it changes nothing, and it makes the method
    remove a uniform flow. Thermal loss: d(2d+1) modes of N·d, T drops by a
    factor ≈ 1 − (2d+1)/N for uncorrelated velocities (1 − 2d/N without k = 0).

    ``projection='sum'`` (default) is Eq. (18) as printed. On random positions
    the plane waves are orthogonal only on average, so a flow leaks into the
    other modes at O(1/√N); ``projection='lstsq'`` instead fits the same modes
    by least squares (a (2d+1)² solve per sample) and reproduces any flow in
    their span exactly.

VACF of relative velocities: the subtraction also removes part of a particle's
*own* velocity (weight (2d+1)/N, resp. 1/n_cell). For independent particles the
integral of the VACF drops by between 1× this static fraction (the particle keeps
its mode / cell during a correlation time) and 2× it (it has moved on), so a
fraction of the Figs. 9–11 shifts at small N is this finite-size effect.

Shear diagnostic, :func:`shear_mode_energy`: transverse momentum density of
the smallest wave vectors j⊥(k) = Σ_i v_i⊥ e^{−ik·r_i}; for uncorrelated
velocities ⟨|j⊥(k)|²⟩ = (d−1)NT (equipartition), so the ratio R =
⟨|j⊥|²⟩/((d−1)NT) is 1 for a homogeneous fluid. Linear fluctuating
hydrodynamics in the scaled dynamics (transverse mode decaying at
η*k² − ζ*/2, with an equilibrium-like noise) gives, as a rough guide,
R ≈ 1/(1 − (L/L_c)²). :func:`check_shear_modes` warns above
``SHEAR_WARN_RATIO`` = 3, i.e. L ≳ 0.8 L_c on that estimate (within ~20 % of the
critical size: long-lived vortices or a developed shear flow).
"""
from __future__ import annotations

import warnings
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import _executables, require_x64

require_x64()

__all__ = [
    "smallest_wavevectors",
    "cell_flow",
    "cell_relative_velocity",
    "fourier_flow",
    "fourier_relative_velocity",
    "relative_velocity",
    "kinetic_temperature",
    "shear_mode_ratios",
    "shear_mode_energy",
    "ShearCheck",
    "check_shear_modes",
    "SHEAR_WARN_RATIO",
]

SHEAR_WARN_RATIO = 3.0


def smallest_wavevectors(dimension: int, box: float) -> jnp.ndarray:
    """K₊: one of each ±pair of the smallest k, (2π/L)ê_a, shape (d, d), in 1/ℓ."""
    return (2.0 * jnp.pi / box) * jnp.eye(dimension)


def _over_samples(one, position, velocity, *args):
    """one(pos (N,d), vel (N,d), *args) mapped over any leading sample axes (call inside jit)."""
    lead = velocity.shape[:-2]
    pos = jnp.broadcast_to(position, lead + position.shape[-2:]).reshape((-1,) + position.shape[-2:])
    vel = velocity.reshape((-1,) + velocity.shape[-2:])
    out = jax.vmap(lambda p, v: one(p, v, *args))(pos, vel)
    return out.reshape(lead + out.shape[1:])


def _f64(x):
    return jnp.asarray(x, jnp.float64)


# ------------------------------------------------------------------ (a) cell method
def _cell_flow_one(position, velocity, box, m: int):
    n, d = velocity.shape
    idx = jnp.clip(jnp.floor(position / box * m).astype(jnp.int32), 0, m - 1)
    flat = jnp.sum(idx * (m ** jnp.arange(d)), axis=-1)
    sums = jax.ops.segment_sum(velocity, flat, num_segments=m**d)
    counts = jax.ops.segment_sum(jnp.ones(n), flat, num_segments=m**d)
    mean = sums / jnp.maximum(counts, 1.0)[:, None]
    return mean[flat]


@partial(_executables.jit, static_argnames=("m",))
def _cell_flow(position, velocity, box, m: int):
    return _over_samples(_cell_flow_one, position, velocity, box, m)


def cell_flow(position, velocity, box: float, m: int = 3):
    """Cell-method local flow at each particle: mean velocity of its subcell (m^d cells).

    position (..., N, d) wrapped in [0, L)^d (ℓ), velocity (..., N, d) (v**) → (..., N, d).
    """
    return _cell_flow(_f64(position), _f64(velocity), box, int(m))


def cell_relative_velocity(position, velocity, box: float, m: int = 3):
    """v_i − u_cell(r_i), paper Sec. III (3³ = 27 subcells by default)."""
    return jnp.asarray(velocity, jnp.float64) - cell_flow(position, velocity, box, m)


# ------------------------------------------------------------------ (b) Fourier method
# Written for any leading sample axes (einsum): faster on CPU than vmap of tiny matmuls.
def _fourier_sum(position, velocity, kvec, include_uniform: bool):
    n = velocity.shape[-2]
    phase = position @ kvec.T  # (..., N, n_k)
    c, s = jnp.cos(phase), jnp.sin(phase)
    # û(k) = (2/N) Σ_i v_i e^{−ik·r_i}, kept as real and imaginary parts (..., n_k, d)
    re = (2.0 / n) * jnp.einsum("...nk,...nd->...kd", c, velocity)
    im = -(2.0 / n) * jnp.einsum("...nk,...nd->...kd", s, velocity)
    # Re[û e^{ik·r_j}] = re cos − im sin, summed over K₊
    u = jnp.einsum("...nk,...kd->...nd", c, re) - jnp.einsum("...nk,...kd->...nd", s, im)
    if include_uniform:
        u = u + jnp.mean(velocity, axis=-2, keepdims=True)
    return u


def _fourier_lstsq(position, velocity, kvec, include_uniform: bool):
    phase = position @ kvec.T
    basis = [jnp.cos(phase), jnp.sin(phase)]
    if include_uniform:
        basis.insert(0, jnp.ones(phase.shape[:-1] + (1,)))
    phi = jnp.concatenate(basis, axis=-1)  # (..., N, n_basis)
    gram = jnp.einsum("...nb,...nc->...bc", phi, phi)
    coef = jnp.linalg.solve(gram, jnp.einsum("...nb,...nd->...bd", phi, velocity))
    return jnp.einsum("...nb,...bd->...nd", phi, coef)


@partial(_executables.jit, static_argnames=("include_uniform", "projection"))
def _fourier_flow(position, velocity, kvec, include_uniform: bool, projection: str):
    position = jnp.broadcast_to(position, velocity.shape)
    one = _fourier_sum if projection == "sum" else _fourier_lstsq
    return one(position, velocity, kvec, include_uniform)


def fourier_flow(position, velocity, box: float, kvectors=None, include_uniform: bool = True,
                 projection: str = "sum"):
    """Local flow of Eqs. (17)–(18) at each particle (normalisation: module docstring).

    position (..., N, d) in ℓ, velocity (..., N, d) in v**, box L in ℓ.
    kvectors : (n_k, d) integer multiples of 2π/L, one of each ±pair (default the
        d axis vectors, |k| = 2π/L). include_uniform : add the k = 0 (mean) term.
    projection : 'sum' — the paper's Eq. (18), û(k) = (2/N)Σ_i v_i e^{−ik·r_i};
        exact for a lattice, with O(1/√N) leakage between modes for random
        positions (the plane waves are orthogonal only on average). 'lstsq' —
        least-squares projection on the same modes (solves the (2n_k+1)² normal
        equations per sample): reproduces any flow in their span exactly at any
        positions and removes exactly d(2n_k+1) degrees of freedom.
    Returns u(r_i), shape (..., N, d).
    """
    d = jnp.shape(velocity)[-1]
    if kvectors is None:
        kvec = smallest_wavevectors(d, box)
    else:
        kvec = (2.0 * jnp.pi / box) * jnp.asarray(kvectors, jnp.float64).reshape(-1, d)
    if projection not in ("sum", "lstsq"):
        raise ValueError("projection must be 'sum' or 'lstsq'")
    return _fourier_flow(_f64(position), _f64(velocity), kvec, bool(include_uniform), projection)


def fourier_relative_velocity(position, velocity, box: float, kvectors=None,
                              include_uniform: bool = True, projection: str = "sum"):
    """v_i − u(r_i) with the Fourier flow of Eqs. (17)–(18) (see :func:`fourier_flow`)."""
    return jnp.asarray(velocity, jnp.float64) - fourier_flow(position, velocity, box, kvectors,
                                                             include_uniform, projection)


def relative_velocity(position, velocity, box: float, method: str = "fourier", **kw):
    """Velocity relative to the local flow; method 'fourier' (Eqs. 17–18), 'cell', or 'none'."""
    if method == "fourier":
        return fourier_relative_velocity(position, velocity, box, **kw)
    if method == "cell":
        return cell_relative_velocity(position, velocity, box, **kw)
    if method == "none":
        return jnp.asarray(velocity, jnp.float64)
    raise ValueError(f"unknown local-flow method {method!r}")


def kinetic_temperature(velocity):
    """Instantaneous T** = Σ_i v_i²/(dN) per sample: (..., N, d) → (...)."""
    v = jnp.asarray(velocity, jnp.float64)
    return jnp.mean(jnp.sum(v * v, axis=-1), axis=-1) / v.shape[-1]


# ------------------------------------------------------------------ shear-mode diagnostic
def _shear_one(position, velocity, kvec):
    phase = position @ kvec.T  # (N, n_k)
    j = jnp.exp(-1j * phase).T @ velocity  # (n_k, d) complex momentum density
    khat = kvec / jnp.linalg.norm(kvec, axis=-1, keepdims=True)
    j_par = jnp.sum(j * khat, axis=-1, keepdims=True) * khat
    jt = j - j_par
    return jnp.sum(jt.real**2 + jt.imag**2, axis=-1)  # (n_k,)


@_executables.jit
def _shear(position, velocity, kvec):
    return _over_samples(_shear_one, position, velocity, kvec)


def shear_mode_ratios(position, velocity, box: float, temperature=None):
    """|j⊥(k)|²/((d−1)NT) for each sample and each k of K₊: (..., N, d) → (..., d).

    temperature : T** (scalar or per sample, shape (...)); default: each
    sample's own kinetic temperature Σv²/(dN). (j⊥(−k) = j⊥(k)*, so K₊ suffices.)
    """
    vel = jnp.asarray(velocity, jnp.float64)
    n, d = vel.shape[-2:]
    kvec = smallest_wavevectors(d, box)
    jt2 = _shear(_f64(position), vel, kvec)
    t = kinetic_temperature(vel) if temperature is None else jnp.asarray(temperature, jnp.float64)
    return jt2 / ((d - 1) * n * jnp.asarray(t)[..., None])


def shear_mode_energy(position, velocity, box: float, temperature=None) -> float:
    """R = ⟨|j⊥(k)|²⟩/((d−1)NT), averaged over the smallest k and the samples.

    1 at equipartition (homogeneous fluid); ≫ 1 means vortices / shear flow.
    See :func:`shear_mode_ratios` for the arguments.
    """
    return float(jnp.mean(shear_mode_ratios(position, velocity, box, temperature)))


class ShearCheck(NamedTuple):
    """Verdict of :func:`check_shear_modes` on a shear-mode energy ratio R (dimensionless)."""

    ratio: float
    flagged: bool
    label: str  # 'equipartition' (< 1.5), 'enhanced' (1.5–threshold), 'shear flow' (> threshold)


def check_shear_modes(ratio: float, threshold: float = SHEAR_WARN_RATIO, warn: bool = True) -> ShearCheck:
    """Classify a shear-mode energy ratio R (:func:`shear_mode_energy`); warn above ``threshold``.

    R < 1.5: equipartition (homogeneous); 1.5 ≤ R ≤ threshold: enhanced long-lived
    shear fluctuations; R > threshold (default 3, L ≳ 0.8 L_c by the estimate in the
    module docstring): shear flow / vortices, homogeneous-state diffusion is suspect.
    """
    r = float(ratio)
    if r > threshold:
        label = "shear flow"
    elif r >= 1.5:
        label = "enhanced"
    else:
        label = "equipartition"
    flagged = r > threshold
    if flagged and warn:
        warnings.warn(
            f"shear-mode energy {r:.3g} × equipartition exceeds {threshold:g}: long-wavelength "
            "shear flow or vortices; the state is not a homogeneous cooling state",
            RuntimeWarning,
            stacklevel=2,
        )
    return ShearCheck(r, flagged, label)
