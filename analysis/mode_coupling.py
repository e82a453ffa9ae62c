"""Mode-coupling contribution of the box's own transverse modes to self-diffusion.

Derivation: docs/theory.md, "Beyond the paper: shear modes and mode coupling",
§3 (Eqs. M1–M6). Units are any consistent set (the callers use the paper's
* units: lengths ℓ, time s, T* = ½): ``viscosity`` η (kinematic, ℓ²/s),
``cooling_rate`` ζ (1/s), ``diffusion`` D (ℓ²/s), ``temperature`` T (per
particle and component, m = 1), ``box`` L (ℓ), ``n`` particles.

A tagged particle is carried by the transverse flow of the periodic box,
u(r) = Σ_{k≠0} u⊥(k)e^{ik·r}; with the mode relaxing at Γ(k) = ηk² − ζ/2 and
the particle's own spreading e^{−Dk²s}, the hydrodynamic part of the VACF is
(Eq. M2)

    ⟨v(s)·v(0)⟩_h = Σ_{k≠0} (d−1)(T/N) R(k) e^{−(ηk² − ζ/2 + Dk²)s},

with R(k) = ηk²/(ηk² − ζ/2) the HCS amplitude over equipartition (Eq. M3,
viscous noise), so D_h = ((d−1)/(dN))T Σ_{k≠0} R(k)/(ηk² − ζ/2 + Dk²). The
sum diverges at large k like its continuum counterpart, which (cut where
hydrodynamics stops) is the ring/vortex part of the bulk (infinite-system) D;
Enskog's D_E does not hold it (docs/theory.md §10, Eq. P2). What this module
returns is the excess of the finite HCS box over the infinite elastic fluid at
the same η + D (Eq. M4):

    ΔD = ((d−1)/(dN))T [ Σ_{k≠0} (R(k)/(ηk²−ζ/2+Dk²) − 1/((η+D)k²))      (HCS, converges)
                        + Σ_{k≠0} 1/((η+D)k²) − V∫d^dk/(2π)^d 1/((η+D)k²) ], (elastic, = −Vξ/(4πL(η+D)))

whose elastic part is the Dünweg–Kremer / Yeh–Hummer finite-size correction
−ξT/(6πn(η+D)L), ξ = 2.837297 (d = 3).

The HCS sum runs over the integer shells |m|² ≤ M² (k = 2πm/L) and adds the
continuum tail of its k⁻⁴ asymptote beyond K = 2πM/L (Eq. M5); it is
infinite when the smallest mode is unstable (ηk_min² ≤ ζ/2, i.e. L ≥ L_c).
Everything broadcasts over the array arguments; the shells are static.
"""
from __future__ import annotations

import math
from functools import cache, partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import erfc

from . import _executables, require_x64

require_x64()

__all__ = [
    "HYDRODYNAMIC_XI",
    "DEFAULT_MAX_INDEX",
    "lattice_shells",
    "ewald_cubic_constant",
    "elastic_lattice_sum",
    "finite_size_correction",
    "transverse_mode_terms",
    "mode_coupling_excess",
    "mode_coupling_excess_measured",
    "mode_coupling_excess_measured_gradient",
]

#: ξ of the simple cubic lattice, (1/V)Σ_{k≠0}4π/k² − ∫d³k/(2π)³ 4π/k² = −ξ/L
#: (Dünweg & Kremer, J. Chem. Phys. 99, 6983 (1993); Yeh & Hummer, J. Phys. Chem.
#: B 108, 15873 (2004)); :func:`ewald_cubic_constant` recomputes it.
HYDRODYNAMIC_XI = 2.837297
#: Shells |m| ≤ DEFAULT_MAX_INDEX of the HCS sum (its tail beyond is O(M⁻³) after Eq. M5).
DEFAULT_MAX_INDEX = 12


@cache
def lattice_shells(max_index: int, dimension: int = 3):
    """(|m|², multiplicity) of the integer vectors 0 < |m| ≤ max_index (all ±), NumPy.

    E.g. d = 3: |m|² = 1, 2, 3, 4 hold 6, 12, 8, 6 vectors.
    """
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {dimension!r}")
    r = np.arange(-max_index, max_index + 1)
    grids = np.meshgrid(*([r] * dimension), indexing="ij")
    m2 = sum(g.astype(np.int64) ** 2 for g in grids).ravel()
    m2 = m2[(m2 > 0) & (m2 <= max_index**2)]
    values, counts = np.unique(m2, return_counts=True)
    return values, counts


def ewald_cubic_constant(splitting: float = math.sqrt(math.pi), terms: int = 4) -> jnp.ndarray:
    """ξ of the unit simple cubic lattice by Ewald summation (float64 JAX).

    −ξ = Σ_{n≠0} erfc(a|n|)/|n| + (1/π)Σ_{m≠0} e^{−π²m²/a²}/m² − π/a² − 2a/√π,
    the potential at a lattice site of the other unit charges in a neutralising
    background, independent of the splitting a (Nijboer & De Wette, Physica 23,
    309 (1957)); ``terms`` shells of each sum (|n|, |m| ≤ terms).
    """
    values, counts = lattice_shells(int(terms), 3)
    r = jnp.sqrt(jnp.asarray(values, jnp.float64))
    c = jnp.asarray(counts, jnp.float64)
    a = jnp.float64(splitting)
    real = jnp.sum(c * erfc(a * r) / r)
    recip = jnp.sum(c * jnp.exp(-(math.pi**2) * r**2 / a**2) / r**2) / math.pi
    return -(real + recip - math.pi / a**2 - 2.0 * a / math.sqrt(math.pi))


def elastic_lattice_sum(cutoff: float) -> jnp.ndarray:
    """Brute-force lattice sum Σ_{m≠0} e^{−m²/R²}/m² − 2π^{3/2}R (d = 3, R = ``cutoff``).

    The Gaussian-regularised sum minus its continuum integral ∫d³m e^{−m²/R²}/m²
    = 2π^{3/2}R. By the Ewald identity it equals −πξ + 1/R² up to terms
    ~e^{−π²R²}: the independent check of :func:`ewald_cubic_constant` (all
    vectors |m| ≤ 6R are summed, e^{−36} ≈ 2e−16 beyond).
    """
    r = float(cutoff)
    values, counts = lattice_shells(math.ceil(6.0 * r), 3)
    v = jnp.asarray(values, jnp.float64)
    return jnp.sum(jnp.asarray(counts, jnp.float64) * jnp.exp(-v / r**2) / v) - 2.0 * math.pi**1.5 * r


def _f64(x):
    return jnp.asarray(x, jnp.float64)


def finite_size_correction(viscosity, diffusion, temperature, n, box, dimension: int = 3):
    """Elastic part of ΔD (Eq. M6): −ξT/(6πn(η+D)L) with n = N/L³ (d = 3 only).

    With D → 0 this is Yeh & Hummer's −ξk_BT/(6πη_s L) (η_s = nmη the dynamic
    viscosity). Units of ``diffusion``.
    """
    if dimension != 3:
        raise ValueError(f"dimension must be 3 for the hydrodynamic finite-size correction, got {dimension!r} "
                         "(in d = 2 the bulk D diverges with L)")
    nu = _f64(viscosity) + _f64(diffusion)
    L = _f64(box)
    number_density = _f64(n) / L**3
    return -HYDRODYNAMIC_XI * _f64(temperature) / (6.0 * math.pi * number_density * nu * L)


def transverse_mode_terms(k2, viscosity, cooling_rate, diffusion):
    """Per-vector HCS summand of Eq. M4: R(k)/(ηk²−ζ/2+Dk²) − 1/((η+D)k²) (times time/ℓ²...).

    R(k) = ηk²/(ηk² − ζ/2); infinite where ηk² ≤ ζ/2 (the mode is unstable).
    """
    eta, a, dd = _f64(viscosity), 0.5 * _f64(cooling_rate), _f64(diffusion)
    k2 = _f64(k2)
    g = eta * k2 - a
    nu = eta + dd
    safe = jnp.where(g > 0, g, 1.0)
    term = eta * k2 / (safe * (safe + dd * k2)) - 1.0 / (nu * k2)
    return jnp.where(g > 0, term, jnp.inf)


def _tail(viscosity, cooling_rate, diffusion, box, max_index, dimension):
    """Eq. M5: continuum tail beyond K = 2πM/L of the asymptote (ζ/2)(2η+D)/(η(η+D)²k⁴)."""
    eta, dd = _f64(viscosity), _f64(diffusion)
    nu = eta + dd
    K = 2.0 * math.pi * max_index / _f64(box)
    V = _f64(box) ** dimension
    return V * 4.0 * math.pi * 0.5 * _f64(cooling_rate) * (eta + nu) / (eta * nu**2 * (2.0 * math.pi) ** 3 * K)


def _shell_terms(viscosity, cooling_rate, diffusion, box, max_index, dimension):
    """(|m|², multiplicity, HCS summand) of every shell, broadcast: (..., n_shells)."""
    values, counts = lattice_shells(max_index, dimension)
    k2 = (2.0 * math.pi / _f64(box)[..., None]) ** 2 * jnp.asarray(values, jnp.float64)
    terms = transverse_mode_terms(k2, _f64(viscosity)[..., None], _f64(cooling_rate)[..., None],
                                  _f64(diffusion)[..., None])
    return jnp.asarray(values, jnp.float64), jnp.asarray(counts, jnp.float64), terms


def _hcs_sum(viscosity, cooling_rate, diffusion, box, max_index, dimension):
    _, counts, terms = _shell_terms(viscosity, cooling_rate, diffusion, box, max_index, dimension)
    return jnp.sum(counts * terms, axis=-1) + _tail(viscosity, cooling_rate, diffusion, box, max_index,
                                                   dimension)


@partial(_executables.jit, static_argnames=("dimension", "max_index"))
def mode_coupling_excess(viscosity, cooling_rate, diffusion, temperature, n, box, dimension: int = 3,
                         max_index: int = DEFAULT_MAX_INDEX):
    """ΔD of the HCS box over the infinite elastic fluid, Eq. M4 (units of ``diffusion``).

    Returns (total, hcs, elastic): ΔD = hcs + elastic, where ``elastic`` is the
    finite-size correction −ξT/(6πn(η+D)L) and ``hcs`` the converging excess of the
    slow HCS modes (+inf if ηk_min² ≤ ζ/2). NaN where N < 2, outside the
    domain. d = 3 only (see :func:`finite_size_correction`). Broadcasts over
    all array arguments.
    """
    pref = (dimension - 1) / dimension * _f64(temperature) / _f64(n)
    hcs = pref * _hcs_sum(viscosity, cooling_rate, diffusion, box, max_index, dimension)
    el = finite_size_correction(viscosity, diffusion, temperature, n, box, dimension)
    valid = _f64(n) >= 2.0  # a box of one particle has no relative flow to carry it
    hcs, el = jnp.where(valid, hcs, jnp.nan), jnp.where(valid, el, jnp.nan)
    return hcs + el, hcs, el


@partial(_executables.jit, static_argnames=("dimension", "max_index"))
def mode_coupling_excess_measured(viscosity, cooling_rate, diffusion, temperature, n, box,
                                  index_squared, rate, energy, dimension: int = 3,
                                  max_index: int = DEFAULT_MAX_INDEX):
    """Eq. M4 with measured modes: the shells |m|² = ``index_squared`` use the run's Γ and R.

    For those shells the summand R(k)/(ηk²−ζ/2+Dk²) becomes energy/(rate + Dk²)
    (``rate`` the fitted decay of C_⊥, ``energy`` = C_⊥(k, 0)/T), the other shells
    and the continuum subtraction keep the Enskog inputs. Returns (total, hcs,
    elastic) as :func:`mode_coupling_excess`; +inf if a measured rate + Dk² ≤ 0,
    NaN if one is NaN. Scalars for the state, arrays (n_shells,) for the shells.
    """
    m2 = _f64(index_squared)
    values, counts, enskog = _shell_terms(viscosity, cooling_rate, diffusion, box, max_index, dimension)
    measured_shell = jnp.isin(values, m2)
    others = jnp.sum(jnp.where(measured_shell, 0.0, counts * enskog)) + _tail(
        viscosity, cooling_rate, diffusion, box, max_index, dimension)
    mult = jnp.sum(jnp.where(values[None, :] == m2[:, None], counts[None, :], 0.0), axis=1)
    k2 = (2.0 * math.pi / _f64(box)) ** 2 * m2
    eta, dd = _f64(viscosity), _f64(diffusion)
    g = _f64(rate) + dd * k2
    measured = jnp.where(g > 0, _f64(energy) / jnp.where(g > 0, g, 1.0), jnp.inf) - 1.0 / ((eta + dd) * k2)
    measured = jnp.where(jnp.isnan(g) | jnp.isnan(_f64(energy)), jnp.nan, measured)
    pref = (dimension - 1) / dimension * _f64(temperature) / _f64(n)
    hcs = pref * (others + jnp.sum(mult * measured))
    el = finite_size_correction(viscosity, diffusion, temperature, n, box, dimension)
    return hcs + el, hcs, el


@partial(_executables.jit, static_argnames=("dimension", "max_index"))
def mode_coupling_excess_measured_gradient(viscosity, cooling_rate, diffusion, temperature, n, box,
                                           index_squared, rate, energy, dimension: int = 3,
                                           max_index: int = DEFAULT_MAX_INDEX):
    """Differentiate :func:`mode_coupling_excess_measured`'s total by the measured ``rate`` and ``energy``.

    Forward-mode, for the linear propagation of the shells' errors. Every input is traced, so
    one compiled program serves every state point with the same number of shells.

    Returns
    -------
    d_rate, d_energy : (n_shells,) arrays, ∂ΔD**/∂Γ_k** (ℓ²) and ∂ΔD**/∂(C_⊥(k, 0)/T) (ℓ²/s*).
    """
    def total(r, e):
        return mode_coupling_excess_measured(viscosity, cooling_rate, diffusion, temperature, n, box,
                                             index_squared, r, e, dimension, max_index)[0]

    return jax.jacfwd(total, argnums=(0, 1))(rate, energy)
