"""Static structure: the pair distribution g(r), its contact value chi(sigma), and S(k).

Units: positions in ell, wrapped into [0, L)^d, box side L and diameter sigma in ell
(sigma/ell = n*); wavevectors in 1/ell. Every function takes samples batched over a
leading axis, positions (nb, N, d), and works in float64 (JAX_ENABLE_X64).

* :func:`pair_histogram` counts, per sample, the pairs i < j whose minimum-image
  distance falls in each of ``bins`` equal bins of [0, r_max) (r_max <= L/2, where the
  minimum image is the nearest image for every direction);
* :func:`pair_distribution` turns counts summed over samples into
  g(r) = counts / (samples * N(N-1)/2 * V_shell(r) / V), the ideal-gas pair count of
  each shell (V_shell = 4 pi (r2^3 - r1^3)/3 in d = 3, pi (r2^2 - r1^2) in d = 2);
* :func:`contact_from_histogram` extrapolates g(r) to r = sigma+ (chi(sigma), the
  contact value that Enskog's D uses, docs/theory.md §2 and §7): a quadratic
  least-squares fit of g over the bins of [sigma, sigma + width), each bin's g taken at
  its centre;
* :func:`virial_contact_value` inverts the collisional virial
  Z = 1 + 2^(d-2) (1 + alpha) phi chi for chi (the engine measures Z, Eq. ``compressibility``);
* :func:`box_wavevectors` and :func:`structure_factor`: S(k) = |sum_j exp(i k.r_j)|^2 / N
  at the box's wavevectors k = (2 pi / L) m, m an integer vector, of the smallest
  shells |m|^2 = 1, 2, ... (k = 0 left out); one value per shell, the mean over its
  vectors. For an ideal gas S = 1; as density clusters form S at the smallest k grows.
"""
from __future__ import annotations

import functools
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np

#: Default bins of g(r) per diameter.
BINS_PER_DIAMETER = 40
#: Default range of the contact fit, in sigma: the bins of [sigma, sigma + CONTACT_FIT_WIDTH sigma).
CONTACT_FIT_WIDTH = 0.25


def _check_batch(positions):
    x = jnp.asarray(positions, dtype=jnp.float64)
    if x.ndim != 3 or x.shape[-1] not in (2, 3):
        raise ValueError(f"positions must have shape (samples, N, d) with d = 2 or 3, not {x.shape}")
    return x


def pair_histogram(positions, box: float, r_max: float, bins: int):
    """Return the pair counts of each sample in ``bins`` equal bins of [0, r_max).

    Parameters
    ----------
    positions : array_like, shape (nb, N, d)
        Wrapped positions, in ell.
    box : float
        Box side L, in ell.
    r_max : float
        Upper edge of the last bin, in ell; at most L/2 (the minimum image).
    bins : int
        Number of bins.

    Returns
    -------
    jax.Array, shape (nb, bins)
        Pairs i < j per bin (float64 counts).
    """
    x = _check_batch(positions)
    if not 0 < r_max <= 0.5 * box * (1 + 1e-12):
        raise ValueError(f"r_max={r_max!r} is not allowed: must be in (0, L/2 = {0.5 * box:g}]")
    if int(bins) < 1:
        raise ValueError(f"bins={bins!r} is not allowed: must be an integer >= 1")
    return _pair_histogram(x, float(box), float(r_max), int(bins))


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _pair_histogram(x, box, r_max, bins):
    n = x.shape[1]
    upper = jnp.arange(n)[:, None] < jnp.arange(n)[None, :]  # each pair once, i < j

    def one(xs):
        dr = xs[:, None, :] - xs[None, :, :]
        dr = dr - box * jnp.round(dr / box)
        r = jnp.sqrt(jnp.sum(dr * dr, axis=-1))
        idx = jnp.floor(r * (bins / r_max)).astype(jnp.int32)
        idx = jnp.where(upper & (r < r_max), idx, bins)  # other pairs: the dropped overflow bin
        return jnp.zeros(bins + 1, jnp.float64).at[idx.ravel()].add(1.0)[:bins]

    return jax.lax.map(one, x)


def shell_volumes(r_max: float, bins: int, dimension: int) -> np.ndarray:
    """Return the volume of each bin's shell of [0, r_max) (4 pi r^2 dr in d = 3, 2 pi r dr in d = 2, exact)."""
    edges = np.linspace(0.0, float(r_max), int(bins) + 1)
    ball = math.pi ** (dimension / 2) / math.gamma(dimension / 2 + 1)
    return ball * np.diff(edges ** dimension)


def pair_distribution(counts, n: int, box: float, r_max: float, dimension: int, samples) -> tuple:
    """Return (bin centres r, g(r)) from pair counts summed over ``samples`` samples.

    Parameters
    ----------
    counts : array_like, shape (..., bins)
        Pair counts (:func:`pair_histogram`), summed over ``samples`` samples.
    n : int
        Particles N.
    box : float
        Box side L, in ell.
    r_max : float
        Upper edge of the last bin, in ell.
    dimension : int
        2 or 3.
    samples : int or array_like
        Samples the counts are summed over (broadcast against the leading axes).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        Bin centres in ell, and g(r) (dimensionless, 1 for an ideal gas).
    """
    counts = np.asarray(counts, dtype=np.float64)
    bins = counts.shape[-1]
    ideal = 0.5 * n * (n - 1) * shell_volumes(r_max, bins, dimension) / float(box) ** dimension
    centres = (np.arange(bins) + 0.5) * (float(r_max) / bins)
    return centres, counts / (np.asarray(samples, dtype=np.float64)[..., None] * ideal)


def contact_value(r, g, sigma: float, width: float = CONTACT_FIT_WIDTH):
    """Return chi(sigma), g extrapolated to r = sigma+ by a quadratic fit over the bins of [sigma, sigma + width sigma).

    Parameters
    ----------
    r : array_like, shape (bins,)
        Bin centres, in ell (:func:`pair_distribution`); the bin edges must fall on sigma.
    g : array_like, shape (..., bins)
        g(r), batched over leading axes.
    sigma : float
        Diameter, in ell.
    width : float
        Range of the fit, in sigma.

    Returns
    -------
    numpy.ndarray, shape (...)
        chi(sigma), dimensionless.
    """
    r = np.asarray(r, dtype=np.float64)
    g = np.asarray(g, dtype=np.float64)
    use = (r > sigma) & (r < sigma * (1.0 + width))
    if use.sum() < 4:
        raise ValueError(f"width={width!r} is not allowed: the contact fit needs at least 4 bins in "
                         f"[sigma, sigma (1 + width)), it has {int(use.sum())}")
    x = (r[use] - sigma) / sigma
    design = np.stack([np.ones_like(x), x, x * x], axis=1)
    coef = np.linalg.lstsq(design, np.moveaxis(g[..., use], -1, 0).reshape(use.sum(), -1), rcond=None)[0]
    return coef[0].reshape(g.shape[:-1])


def virial_contact_value(compressibility, density, restitution, dimension: int):
    """Return chi from the collisional virial, inverting Z = 1 + 2^(d-2) (1 + alpha) phi chi.

    Parameters
    ----------
    compressibility : array_like
        Z = p/(nT) measured from the collisions' momentum transfer (Engine.observables).
    density : float
        n*.
    restitution : float
        alpha; the momentum transfer of a collision carries (1 + alpha)/2 of the elastic one.
    dimension : int
        2 or 3.

    Returns
    -------
    numpy.ndarray
        chi, dimensionless (at alpha = 1: (Z - 1)/(4 phi) in d = 3, (Z - 1)/(2 phi) in d = 2).
    """
    ball = math.pi ** (dimension / 2) / math.gamma(dimension / 2 + 1)
    phi = ball / 2.0 ** dimension * float(density)
    return (np.asarray(compressibility, dtype=np.float64) - 1.0) / (
        2.0 ** (dimension - 2) * (1.0 + float(restitution)) * phi)


def box_wavevectors(box: float, dimension: int, shells: int = 3) -> tuple:
    """Return (wavevectors (K, d) in 1/ell, shell index (K,), |m|^2 of each shell) of the smallest shells.

    k = (2 pi / L) m over the integer vectors m with |m|^2 among the ``shells`` smallest
    non-zero values; of each pair +-m only one is kept (|sum exp(i k.r)|^2 is the same).
    """
    rng = range(-3, 4)
    ms = [m for m in itertools.product(rng, repeat=dimension) if any(m)]
    # one of each +-m: the first non-zero component positive
    ms = [m for m in ms if next(c for c in m if c) > 0]
    norms = sorted({sum(c * c for c in m) for m in ms})[:int(shells)]
    keep = [m for m in ms if sum(c * c for c in m) in norms]
    keep.sort(key=lambda m: (sum(c * c for c in m), m))
    shell = np.array([norms.index(sum(c * c for c in m)) for m in keep], np.int64)
    k = 2.0 * math.pi / float(box) * np.array(keep, dtype=np.float64)
    return k, shell, np.array(norms, np.int64)


def structure_factor(positions, wavevectors):
    """Return S(k) = |sum_j exp(i k.r_j)|^2 / N of each sample at each wavevector.

    Parameters
    ----------
    positions : array_like, shape (nb, N, d)
        Positions, in ell.
    wavevectors : array_like, shape (K, d)
        In 1/ell (:func:`box_wavevectors`).

    Returns
    -------
    jax.Array, shape (nb, K)
        S(k), dimensionless.
    """
    x = _check_batch(positions)
    return _structure_factor(x, jnp.asarray(wavevectors, dtype=jnp.float64))


@jax.jit
def _structure_factor(x, k):
    phase = jnp.einsum("bnd,kd->bkn", x, k)
    re = jnp.sum(jnp.cos(phase), axis=-1)
    im = jnp.sum(jnp.sin(phase), axis=-1)
    return (re * re + im * im) / x.shape[1]


def shell_means(values, shell, shells: int):
    """Return the mean of ``values`` (..., K) over the wavevectors of each shell: (..., shells)."""
    values = np.asarray(values, dtype=np.float64)
    shell = np.asarray(shell)
    return np.stack([values[..., shell == s].mean(axis=-1) for s in range(int(shells))], axis=-1)
