"""Point keys and seeds: the name of a point's files and its random seed, from its exact values.

Both rules are described in :mod:`granular.sweep` and written, in words, into every
sweep's manifest (:data:`SEED_RULE`, :data:`KEY_RULE`).
"""
from __future__ import annotations

import math
import struct
from typing import Tuple

import numpy as np

__all__ = ["point_key", "point_seed", "SEED_RULE", "KEY_RULE", "DENSITY_DECIMALS", "RESTITUTION_DECIMALS"]

#: Decimals of the readable labels of n* and alpha in a point key.
DENSITY_DECIMALS, RESTITUTION_DECIMALS = 4, 3
#: The seed rule in words (written into sweep.json).
SEED_RULE = ("SeedSequence(base_seed, spawn_key=(d, N, round(1e6*density), round(1e6*restitution), replica"
             "[, float64 bits of density, float64 bits of restitution])).generate_state(1, uint32)[0]; "
             "the bits are appended only when density or restitution is not a multiple of 1e-6")
#: The key rule in words (written into sweep.json).
KEY_RULE = (f"d{{d}}_N{{N}}_n{{density:.{DENSITY_DECIMALS}f}}_a{{restitution:.{RESTITUTION_DECIMALS}f}}_r{{replica}}; "
            "a value that the rounded label does not represent exactly is written as repr(float) instead")


# ----------------------------------------------------------------- points and seeds
def _micro(x: float) -> int:
    """round(1e6 x): the value in units of 1e-6 (the seed rule's integer key)."""
    return int(round(1e6 * float(x)))


def _exact_micro(x: float) -> bool:
    return math.isfinite(x) and _micro(x) / 1e6 == float(x)


def _bits(x: float) -> int:
    """Return the IEEE-754 float64 bit pattern of ``x`` as a non-negative integer."""
    return int.from_bytes(struct.pack("<d", float(x)), "little")


def _spawn_key(n, density, restitution, dimension, replica) -> Tuple[int, ...]:
    rho, alpha = float(density), float(restitution)
    key = (int(dimension), int(n), _micro(rho), _micro(alpha), int(replica))
    if not (_exact_micro(rho) and _exact_micro(alpha)):
        # Two values closer than 1e-6 would share the rounded integers: add the exact values.
        key += (_bits(rho), _bits(alpha))
    return key


def point_seed(base_seed: int, n: int, density: float, restitution: float,
               dimension: int = 3, replica: int = 0) -> int:
    """Return the seed of one state point (:data:`SEED_RULE`).

    Parameters
    ----------
    base_seed : int
        ``[sweep] base_seed``.
    n, density, restitution, dimension, replica
        The point: N, n* = n sigma^d (dimensionless), alpha, d and the replica index.

    Returns
    -------
    int
        ``SeedSequence(base_seed, spawn_key=(d, N, round(1e6 n*), round(1e6 alpha), replica))
        .generate_state(1, uint32)[0]``; when n* or alpha is not a multiple of 1e-6 the
        spawn key also holds their float64 bit patterns, so that distinct points never
        share a seed. The key is the point itself, not its position in the grid: adding
        or removing points never changes another point's seed.
    """
    child = np.random.SeedSequence(int(base_seed),
                                   spawn_key=_spawn_key(n, density, restitution, dimension, replica))
    return int(child.generate_state(1, np.uint32)[0])


def _label(x: float, decimals: int) -> str:
    """``x`` with ``decimals`` decimals if that string is exactly ``x``, else ``repr(x)``."""
    x = float(x)
    s = f"{x:.{decimals}f}"
    return s if float(s) == x else repr(x)


def point_key(n: int, density: float, restitution: float, dimension: int = 3, replica: int = 0) -> str:
    """File-system-safe name of a point, unique for its exact values (:data:`KEY_RULE`).

    Parameters
    ----------
    n, density, restitution, dimension, replica
        N, n* (dimensionless), alpha, d and the replica index.

    Returns
    -------
    str
        e.g. ``d3_N108_n0.2500_a0.700_r0``; a value that the 4-decimal (n*) or 3-decimal
        (alpha) label does not represent exactly is written as ``repr(float)``
        (``n0.25001``), so two different values never get the same key, and the keys of
        the values the labels do represent are those of earlier versions.
    """
    return (f"d{int(dimension)}_N{int(n)}_n{_label(density, DENSITY_DECIMALS)}"
            f"_a{_label(restitution, RESTITUTION_DECIMALS)}_r{int(replica)}")


