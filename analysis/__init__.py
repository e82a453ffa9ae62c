"""JAX analysis stack for granular (the ground floor: pure functions of arrays).

Everything here is float64. JAX defaults to float32 and keeps its precision in one
global switch, so every JAX module of this package turns float64 on when it is
imported (:func:`require_x64`, through ``jax.config``), and sets nothing else.
An explicit ``JAX_ENABLE_X64=0`` in the environment is the user's choice: it is
refused with one line rather than overridden.
This package never imports Numba; the engine never imports JAX.
"""
import os

_FALSE = ("0", "false", "off", "no")


def require_x64() -> None:
    """Turn JAX's float64 on, or raise where the user turned it off (see the module docstring).

    Every JAX module of this package calls it on import; the package itself
    imports no JAX, so :mod:`analysis.constants` loads without it.

    Raises
    ------
    RuntimeError
        When ``JAX_ENABLE_X64`` is set to a false value (0, false, off, no) in the
        environment and JAX runs in float32.
    """
    import jax

    if jax.config.jax_enable_x64:
        return
    if os.environ.get("JAX_ENABLE_X64", "1").strip().lower() in _FALSE:
        raise RuntimeError(
            "granular's analysis needs float64 JAX, and JAX_ENABLE_X64 is set to "
            f"{os.environ['JAX_ENABLE_X64']!r}: unset it or set it to 1"
        )
    jax.config.update("jax_enable_x64", True)
