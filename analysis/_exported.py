"""Traced programs kept on disk (jax.export), so a new process skips Python tracing too.

JAX's persistent compilation cache (configured by the caller, e.g. granular's
``JAX_COMPILATION_CACHE_DIR``) saves XLA compilation, but every process still
traces each jitted function in Python first; for the memory-kernel fit (optax
L-BFGS inside ``lax.while_loop`` under ``vmap``) the tracing alone takes seconds.
:func:`call` serializes the traced program (StableHLO, :func:`jax.export.export`)
next to the compilation cache, keyed by the function, the argument shapes and
dtypes, the static arguments, the JAX version and the source of the defining
module, and later processes deserialize it instead of tracing. The memory-kernel
fit takes this path only where the compiled executables are not stored
(analysis._executables), which saves the lowering and compilation too. Without a
compilation-cache folder, inside another trace, or without the optional
``flatbuffers`` package (which jax.export's serialization needs), it simply
calls the function.
"""
from __future__ import annotations

import hashlib
import inspect
import os

import jax

__all__ = ["call"]

_memo: dict = {}
_available = True


def compilation_cache_folder():
    """Return JAX's persistent-cache folder as the caller configured it, or None (no cache)."""
    return os.environ.get("JAX_COMPILATION_CACHE_DIR") or jax.config.jax_compilation_cache_dir or None


def _folder():
    base = compilation_cache_folder()
    return None if base is None else os.path.join(base, "exported")


def _source_hash(fn) -> str:
    try:
        src = inspect.getsource(inspect.getmodule(fn))
    except (OSError, TypeError):
        return "nosource"
    return hashlib.sha256(src.encode()).hexdigest()[:16]


def call(jitted, args: tuple, static: dict, name: str):
    """``jitted(*args, **static)``, through a serialized exported program when possible.

    Parameters
    ----------
    jitted : a ``jax.jit`` function whose static arguments are given in ``static``.
    args : array arguments (traced).
    static : keyword arguments that are static (part of the key).
    name : a stable name of the function (part of the key).

    Returns
    -------
    The function's outputs (the same pytree).
    """
    global _available
    if not _available or any(isinstance(a, jax.core.Tracer) for a in jax.tree.leaves(args)):
        return jitted(*args, **static)
    folder = _folder()
    if folder is None:
        return jitted(*args, **static)
    try:
        import flatbuffers  # noqa: F401  (jax.export serialization needs it)
    except ImportError:
        _available = False
        return jitted(*args, **static)
    # device_put, not jnp.asarray: the latter compiles a program per NumPy input
    args = tuple(jax.device_put(a) for a in args)
    sig = repr((name, [(a.shape, str(a.dtype)) for a in args], sorted(static.items()),
                jax.__version__, _source_hash(jitted), jax.default_backend()))
    key = hashlib.sha256(sig.encode()).hexdigest()[:32]
    exp = _memo.get(key)
    if exp is None:
        path = os.path.join(folder, f"{name}-{key}.bin")
        try:
            with open(path, "rb") as fh:
                exp = jax.export.deserialize(bytearray(fh.read()))
        except (OSError, ValueError):
            exp = None
        if exp is None:
            exp = jax.export.export(jax.jit(lambda *a: jitted(*a, **static)))(*args)
            try:
                os.makedirs(folder, exist_ok=True)
                tmp = f"{path}.{os.getpid()}.tmp"
                with open(tmp, "wb") as fh:
                    fh.write(exp.serialize())
                os.replace(tmp, path)  # atomic: concurrent processes never read half a file
            except OSError:
                pass
        _memo[key] = exp
    return exp.call(*args)
