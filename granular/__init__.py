"""granular: diffusion in granular fluids (Lutsko, Brey & Dufty, PRE 65, 051304 (2002)).

The engine (``granular.engine``) imports without JAX; the analysis stack is the
separate package ``analysis``; ``granular.run`` and ``granular.cli`` join the two.

Importing ``granular`` configures JAX once (:func:`granular._jax.configure`, which
imports no JAX itself): float64 (``JAX_ENABLE_X64=1``, unless the user set it) and
the persistent compilation cache in ``~/.cache/granular/jax`` (opt out with
``GRANULAR_JAX_CACHE=0``). Before that it sets glibc's allocator to keep freed
memory for reuse (:func:`granular._malloc.keep_freed_memory`; opt out with
``GRANULAR_KEEP_MEMORY=0``), so the per-block analysis does not fault in a new
working set at every block.
"""
from ._malloc import keep_freed_memory as _keep_freed_memory

_keep_freed_memory()

from ._jax import configure as _configure_jax  # noqa: E402

_configure_jax()

from .params import ParameterError, RunParams  # noqa: E402

__version__ = "0.1.0"
__all__ = ["RunParams", "ParameterError", "__version__"]
