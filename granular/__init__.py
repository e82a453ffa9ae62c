"""granular: diffusion in granular fluids (Lutsko, Brey & Dufty, PRE 65, 051304 (2002)).

The engine (``granular.engine``) imports without JAX; the analysis stack is the
separate package ``analysis``; ``granular.run`` and ``granular.cli`` join the two.

Importing ``granular`` changes nothing in the process: no environment variable,
no file, no allocator setting. The settings that make runs fast are made by
:func:`configure`, which the ``granular`` command, the run pipeline
(``granular.run.run``, ``resume``, ``run_point``) and ``granular.report.results``
call, and which a notebook may call first. (The analysis modules turn JAX's
float64 on when they load, the one setting they need: ``analysis.require_x64``.)
"""
from .params import ParameterError, RunParams

__version__ = "0.1.0"
__all__ = ["RunParams", "ParameterError", "configure", "__version__"]


def configure() -> None:
    """Set the process up for granular's runs; idempotent.

    * One malloc arena for every thread (``granular._malloc.single_arena``), so
      that a run can keep freed memory for its next block; it must come before
      JAX starts XLA's threads, so call this before the first JAX computation.
      ``GRANULAR_KEEP_MEMORY=0`` opts out.
    * JAX in float64 and the persistent compilation cache in
      ``~/.cache/granular/jax`` (``granular._jax.configure``; ``GRANULAR_JAX_CACHE=0``
      opts out, ``GRANULAR_JAX_CACHE=DIR`` moves it). It sets JAX's options through
      the environment where JAX is not imported yet, else through ``jax.config``.

    Options the user set in the environment take precedence.
    """
    from ._jax import configure as configure_jax
    from ._malloc import single_arena

    single_arena()
    configure_jax()
