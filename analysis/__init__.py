"""JAX analysis stack for granular (the ground floor: pure functions of arrays).

Everything here is float64. JAX defaults to float32, and this package refuses
to run that way rather than switching precision behind the user's back.
Turn float64 on *before* JAX is first imported, either with the environment
variable ``JAX_ENABLE_X64=1`` or with::

    import jax
    jax.config.update("jax_enable_x64", True)

Importing ``granular`` (the package and its command line) sets it for you before
JAX loads (``granular/_jax.py``, the one place it is set).
This package never imports Numba; the engine never imports JAX.
"""


def require_x64() -> None:
    """Raise if JAX is not in float64 mode (see the module docstring).

    Every JAX module of this package calls it on import; the package itself
    imports no JAX, so :mod:`analysis.constants` loads without it.
    """
    import jax

    if not jax.config.jax_enable_x64:
        raise RuntimeError(
            "granular's analysis needs float64 JAX: set the environment variable "
            "JAX_ENABLE_X64=1, or call jax.config.update('jax_enable_x64', True) "
            "before importing analysis"
        )

