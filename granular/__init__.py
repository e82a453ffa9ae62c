"""granular: diffusion in granular fluids (Lutsko, Brey & Dufty, PRE 65, 051304 (2002)).

The engine (``granular.engine``) imports without JAX; the analysis stack is the
separate package ``analysis``; ``granular.run`` and ``granular.cli`` join the two.

Importing ``granular`` configures JAX once (:func:`granular._jax.configure`, which
imports no JAX itself): float64 (``JAX_ENABLE_X64=1``, unless the user set it) and
the persistent compilation cache in ``~/.cache/granular/jax`` (opt out with
``GRANULAR_JAX_CACHE=0``). Before that it gives glibc's allocator one arena for
every thread (:func:`granular._malloc.single_arena`; opt out with
``GRANULAR_KEEP_MEMORY=0``), so that a run can keep freed memory for its next block.
"""
from ._malloc import single_arena as _single_arena

_single_arena()

from ._jax import configure as _configure_jax  # noqa: E402

_configure_jax()

from .params import ParameterError, RunParams  # noqa: E402

__version__ = "0.1.0"
__all__ = ["RunParams", "ParameterError", "__version__"]
