"""Checks of the Python-level arguments of the analysis objects and functions.

Each raises one ValueError that names the argument and its allowed range, the way
``granular``'s ParameterError does on the command line. They run on the host, before
any jitted program: an argument that is a JAX tracer (a caller jitting through) is
passed as it is.
"""
from __future__ import annotations

import math
import numbers

import numpy as np


def _traced(value) -> bool:
    """Whether `value` is a JAX tracer (its value unknown until the program runs)."""
    import jax

    return isinstance(value, jax.core.Tracer)


def positive_finite(name: str, value, unit: str = ""):
    """Return `value` as a float > 0 and finite (a tracer unchanged); else a ValueError naming `name`.

    Parameters
    ----------
    name : str
        The argument's name, for the message.
    value : float
        The value to check.
    unit : str
        Its unit, for the message (e.g. "s*").

    Returns
    -------
    float
        ``float(value)``.
    """
    if _traced(value):
        return value
    allowed = f"must be a finite number > 0{' (in ' + unit + ')' if unit else ''}"
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}={value!r} is not allowed: {allowed}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is not allowed: {allowed}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name}={value!r} is not allowed: {allowed}")
    return v


def integer_at_least(name: str, value, minimum: int, what: str = "") -> int:
    """Return `value` as an int >= `minimum`; else a ValueError naming `name`.

    Parameters
    ----------
    name : str
        The argument's name, for the message.
    value : int
        The value to check (a Python or NumPy integer, or an integral float).
    minimum : int
        The smallest value allowed.
    what : str
        What it counts, for the message (e.g. "samples per block").

    Returns
    -------
    int
        ``int(value)``.
    """
    allowed = f"must be an integer >= {minimum}{' (' + what + ')' if what else ''}"
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}={value!r} is not allowed: {allowed}")
    if isinstance(value, numbers.Integral):
        v = int(value)
    elif isinstance(value, numbers.Real) and math.isfinite(value) and value == int(value):
        v = int(value)
    else:
        raise ValueError(f"{name}={value!r} is not allowed: {allowed}")
    if v < minimum:
        raise ValueError(f"{name}={value!r} is not allowed: {allowed}")
    return v


def dimension(value) -> int:
    """Return the dimension d as the int 2 or 3; else a ValueError naming ``dimension``.

    Parameters
    ----------
    value : int
        The dimension to check (an integral float passes).

    Returns
    -------
    int
        2 (disks) or 3 (spheres).
    """
    ok = (not isinstance(value, (bool, np.bool_)) and isinstance(value, numbers.Real)
          and math.isfinite(value) and value in (2, 3))
    if not ok:
        raise ValueError(f"dimension={value!r} is not allowed: must be 2 or 3")
    return int(value)
