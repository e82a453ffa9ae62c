"""Compiled programs kept on disk as XLA executables, so that a new process neither traces, lowers nor compiles them.

JAX's persistent compilation cache (configured by the caller, e.g. granular's
``JAX_COMPILATION_CACHE_DIR``) saves XLA's compilation, but a new process still
traces every jitted function in Python and lowers it to StableHLO to find the
cache entry: 20-60 ms a program, a second or more for the two dozen programs of
a run's results step (docs/performance.md, "Executables kept on disk"). :func:`jit`
is ``jax.jit`` with one more step: a call with concrete arguments looks up the
function's compiled executable for their shapes, dtypes and static arguments, first
in memory, then in a folder next to the compilation cache, and builds and stores it
otherwise (``jax.experimental.serialize_executable``).

The executable is the very program ``jax.jit`` would run (the same lowering, compiled
by XLA from it, never taken from the compilation cache, whose executables cannot be
serialized again), so the numbers are those of the plain call, bit for bit. A call
under a trace (inside another jit, vmap, grad) is the plain jitted function. The
first run of an executable read from a file is waited for; one that cannot run is
compiled again. ``prepare(*args)`` reads or builds a program without running it.

Each file starts with the SHA-256 of its contents (:data:`ENTRY_MAGIC`), checked before
anything of it is unpickled or loaded: a file that fails it (a changed byte, a file cut
short) is removed and built again, with one warning line on stderr. Files are written to
a temporary name and renamed, so processes filling the same folder at once never read
half a file; a folder that cannot be written to leaves every program built in memory.

The folder is ``<compilation cache>/executables/<fingerprint>``; the fingerprint
covers the source of every module of ``analysis``, the versions of Python, JAX,
jaxlib, NumPy, SciPy and optax, the backend, the CPU's model and feature flags,
``XLA_FLAGS`` and the float64 setting, so that a program is never read back by a
different code or machine. Without a compilation-cache folder, with
``GRANULAR_JAX_EXECUTABLES=0``, or when a stored executable cannot be read or run,
the call is the plain jitted one. Each process that uses a folder touches it; when a
new fingerprint's folder is made, the folders of earlier fingerprints beyond the
``KEEP_FOLDERS - 1`` most recently used are removed (an upgrade or a code change
leaves at most a few behind, not one per version).
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.metadata
import inspect
import os
import pickle
import platform
import shutil
import sys
import threading
from typing import Optional

import jax

from ._exported import compilation_cache_folder

__all__ = ["jit", "folder", "EXECUTABLES_ENV"]

#: Environment variable: "0" (or "off", "no", "false") turns the executables off.
EXECUTABLES_ENV = "GRANULAR_JAX_EXECUTABLES"
_OFF = ("0", "off", "no", "false", "none")
#: Fingerprint folders kept: the current one and the most recently used others.
KEEP_FOLDERS = 3
_FINGERPRINT_HEX = 24  # hex digits of a fingerprint: only such folder names are ever removed

_lock = threading.RLock()
_memo: dict = {}  # key -> loaded or built executable (jax.stages.Compiled)
_state: dict = {}  # "folder": the folder of this fingerprint (None: off), once per process


def _cpu_identity() -> str:
    """Return the CPU's model name and feature flags (Linux /proc/cpuinfo), else the platform's words."""
    try:
        with open("/proc/cpuinfo") as fh:
            lines = [ln for ln in fh if ln.startswith(("model name", "flags", "Features", "CPU part"))]
        return "".join(sorted(set(lines)))
    except OSError:
        return f"{platform.machine()} {platform.processor()}"


def _version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "absent"


def _fingerprint() -> str:
    """SHA-256 of everything a stored executable depends on besides its own key (module docstring)."""
    h = hashlib.sha256()
    here = os.path.dirname(os.path.abspath(__file__))
    for name in sorted(os.listdir(here)):
        if name.endswith(".py"):
            with open(os.path.join(here, name), "rb") as fh:
                h.update(name.encode() + b"\0" + fh.read() + b"\0")
    device = jax.devices()[0]
    parts = [sys.version, jax.__version__, *(_version(p) for p in ("jaxlib", "numpy", "scipy", "optax")),
             jax.default_backend(), str(getattr(device.client, "platform_version", "")), str(device.device_kind),
             _cpu_identity(), os.environ.get("XLA_FLAGS", ""), str(jax.config.jax_enable_x64)]
    h.update("\0".join(parts).encode())
    return h.hexdigest()[:_FINGERPRINT_HEX]


def folder() -> Optional[str]:
    """Return the folder of this process's stored executables, or None when they are off."""
    if "folder" not in _state:
        base = compilation_cache_folder()
        off = os.environ.get(EXECUTABLES_ENV, "").strip().lower() in _OFF
        try:
            _state["folder"] = None if (off or not base) else os.path.join(base, "executables", _fingerprint())
        except Exception:
            _state["folder"] = None
        if _state["folder"]:
            with contextlib.suppress(OSError):
                os.utime(_state["folder"])  # used now: the pruning keeps the most recently used
    return _state["folder"]


def _is_fingerprint(name: str) -> bool:
    return len(name) == _FINGERPRINT_HEX and all(c in "0123456789abcdef" for c in name)


def prune(current: str, keep: int = KEEP_FOLDERS) -> list:
    """Remove the fingerprint folders beside ``current`` but the ``keep - 1`` most recently used.

    Only folders named like a fingerprint are considered; ``current`` is always kept. A
    process of other code that still reads a removed folder compiles its programs again.
    Returns the folders removed.
    """
    parent = os.path.dirname(current)
    others = []
    with contextlib.suppress(OSError):
        for name in os.listdir(parent):
            path = os.path.join(parent, name)
            if _is_fingerprint(name) and path != current and os.path.isdir(path):
                with contextlib.suppress(OSError):
                    others.append((os.stat(path).st_mtime, path))
    others.sort(reverse=True)
    removed = [path for _, path in others[max(keep - 1, 0):]]
    for path in removed:
        shutil.rmtree(path, ignore_errors=True)
    return removed


def _signature(x) -> tuple:
    typeof = getattr(jax, "typeof", None) or jax.api_util.shaped_abstractify  # JAX before 0.6: the latter
    a = typeof(x)
    return tuple(a.shape), str(a.dtype), bool(getattr(a, "weak_type", False))


#: First bytes of a stored executable: then the SHA-256 (hex) of the rest, a newline, and the rest.
ENTRY_MAGIC = b"granular-executable sha256="
_DIGEST_HEX = 64


def _seal(data: bytes) -> bytes:
    """Return ``data`` behind its header (:data:`ENTRY_MAGIC`, its SHA-256, a newline)."""
    return ENTRY_MAGIC + hashlib.sha256(data).hexdigest().encode() + b"\n" + data


def _unseal(blob: bytes) -> Optional[bytes]:
    """Return the data of a sealed entry whose SHA-256 matches, else None (flipped bytes, truncation)."""
    head = len(ENTRY_MAGIC) + _DIGEST_HEX + 1
    if len(blob) < head or not blob.startswith(ENTRY_MAGIC) or blob[head - 1:head] != b"\n":
        return None
    data = blob[head:]
    return data if hashlib.sha256(data).hexdigest().encode() == blob[len(ENTRY_MAGIC):head - 1] else None


def _drop(path: str, why: str) -> None:
    """Remove a bad entry and say so in one line (it is built again)."""
    with contextlib.suppress(OSError):
        os.remove(path)
    sys.stderr.write(f"granular: warning: the stored executable {path} {why}; it is dropped and built again\n")


def _load(path: str):
    """Return the executable stored at ``path``, or None (absent, or dropped: :func:`_drop`).

    The entry's SHA-256 is checked before a byte of it is unpickled or handed to XLA: a
    changed byte in a stored executable made the process crash when it ran.
    """
    from jax.experimental import serialize_executable

    try:
        with open(path, "rb") as fh:
            blob = fh.read()
    except OSError:  # absent (or unreadable): built, and stored where the folder allows
        return None
    data = _unseal(blob)
    if data is None:
        _drop(path, "fails its checksum (damaged or cut short)")
        return None
    try:
        payload, in_tree, out_tree = pickle.loads(data)
        return serialize_executable.deserialize_and_load(payload, in_tree, out_tree)
    except Exception:
        _drop(path, "cannot be loaded")
        return None


def _compile_fresh(lowered):
    """Compile ``lowered`` by XLA, not from the persistent cache.

    An executable read back from the cache cannot be serialized again: its functions
    are missing when the copy is loaded.
    """
    from jax._src import compilation_cache
    from jax._src import config as jax_config

    # the cache's "is it used" answer is kept per process: asked again, in this thread, with it off
    with jax_config.enable_compilation_cache(False):
        compilation_cache.reset_cache()
        try:
            return lowered.compile()
        finally:
            compilation_cache.reset_cache()


#: The event JAX records when a compilation was read from its persistent cache.
_CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"
_this_thread = threading.local()  # .cache_hit: the last compilation of this thread came from the cache
_listening: list = []


def _note_cache_hit(event: str, **_kwargs) -> None:
    if event == _CACHE_HIT_EVENT:
        _this_thread.cache_hit = True  # listeners run in the thread that compiles


def _compile(lowered):
    """Return (executable, whether it is one XLA compiled here) for ``lowered``.

    :func:`_compile_fresh` turns the persistent cache off for the compilation, but the
    cache's on/off answer is shared by the process's threads: should another thread's
    compilation have turned it back on meanwhile, the executable was read from the cache,
    and such an executable must not be stored (JAX's cache-hit event tells).
    """
    try:
        if not _listening:
            jax.monitoring.register_event_listener(_note_cache_hit)
            _listening.append(True)
        _this_thread.cache_hit = False
        compiled = _compile_fresh(lowered)
    except (ImportError, AttributeError, TypeError):  # a JAX without these internals: compiled, not stored
        return lowered.compile(), False
    return compiled, not _this_thread.cache_hit


def _store(compiled, path: str) -> None:
    """Write ``compiled``'s serialized executable to ``path`` (atomically; nothing where it cannot)."""
    from jax.experimental import serialize_executable

    try:
        data = serialize_executable.serialize(compiled)
        here = os.path.dirname(path)
        new_folder = not os.path.isdir(here)
        os.makedirs(here, exist_ok=True)
        if new_folder:
            prune(here)
        tmp = f"{path}.{os.getpid()}.{threading.get_ident()}.tmp"
        with open(tmp, "wb") as fh:
            fh.write(_seal(pickle.dumps(data, protocol=pickle.HIGHEST_PROTOCOL)))
        os.replace(tmp, path)  # atomic: a concurrent process never reads half a file
    except Exception:
        pass


class _Program:
    """A ``jax.jit`` function whose concrete calls run stored executables (:func:`jit`)."""

    def __init__(self, fun, static_argnames=(), key=None):
        names = (static_argnames,) if isinstance(static_argnames, str) else tuple(static_argnames or ())
        self._jitted = jax.jit(fun, static_argnames=names)
        self._static_names = frozenset(names)
        params = list(inspect.signature(fun).parameters.values())
        positional = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
        self._static_positions = {i: p.name for i, p in enumerate(params)
                                  if p.name in self._static_names and p.kind in positional}
        self._name = f"{fun.__module__}.{fun.__qualname__}"
        self._extra = repr(key)
        # a closure is told apart from its siblings only by ``key``: without one, never stored
        self._storable = key is not None or "<locals>" not in fun.__qualname__
        self._keys: set = set()
        functools.update_wrapper(self, fun)

    def _split(self, args, kwargs):
        """(key, dynamic positional arguments, dynamic keyword arguments) of a call."""
        dynamic_args = tuple(a for i, a in enumerate(args) if i not in self._static_positions)
        dynamic_kwargs = {k: v for k, v in kwargs.items() if k not in self._static_names}
        # by name, however given: the dynamic arguments, and so the executable, are the same
        named = self._static_positions
        static = sorted([(named[i], repr(a)) for i, a in enumerate(args) if i in named]
                        + [(k, repr(v)) for k, v in kwargs.items() if k in self._static_names])
        leaves, tree = jax.tree.flatten((dynamic_args, dynamic_kwargs))
        sig = repr((self._name, self._extra, static, str(tree), [_signature(x) for x in leaves]))
        return hashlib.sha256(sig.encode()).hexdigest()[:32], dynamic_args, dynamic_kwargs

    def _path(self, key: str) -> str:
        return os.path.join(folder(), f"{self._name.rsplit('.', 1)[-1][:40]}-{key}.exe")

    def _entry(self, key: str, args, kwargs) -> list:
        """Return [executable, run before?] for ``key``: from memory, from its file, or compiled now and stored."""
        entry = _memo.get(key)
        if entry is None:
            with _lock:
                entry = _memo.get(key)
                if entry is None:
                    loaded = _load(self._path(key))
                    if loaded is not None:
                        entry = [loaded, False]
                    else:
                        entry = [self._build(key, args, kwargs), True]
                    _memo[key] = entry
                    self._keys.add(key)
        return entry

    def _build(self, key: str, args, kwargs):
        compiled, fresh = _compile(self._jitted.lower(*args, **kwargs))
        if fresh:  # an executable read from the compilation cache cannot be stored (_compile_fresh)
            _store(compiled, self._path(key))
        return compiled

    def _usable(self, args, kwargs) -> bool:
        return self._storable and folder() is not None and \
            not any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((args, kwargs)))

    def __call__(self, *args, **kwargs):
        if not self._usable(args, kwargs):
            return self._jitted(*args, **kwargs)
        key, dynamic_args, dynamic_kwargs = self._split(args, kwargs)
        entry = self._entry(key, args, kwargs)
        if entry[1]:
            return entry[0](*dynamic_args, **dynamic_kwargs)
        # the first run of an executable read from a file is waited for: one that cannot run
        # here fails now (not in a later transfer) and is compiled again
        try:
            out = jax.block_until_ready(entry[0](*dynamic_args, **dynamic_kwargs))
        except Exception:
            with contextlib.suppress(OSError):
                os.remove(self._path(key))
            with _lock:
                entry[0] = self._build(key, args, kwargs)
            out = entry[0](*dynamic_args, **dynamic_kwargs)
        entry[1] = True
        return out

    def prepare(self, *args, **kwargs) -> None:
        """Have the program of these arguments ready (read or compiled) without running it.

        Without a store, it is lowered and compiled (``jax.jit(...).lower(...).compile()``),
        so that the plain call that follows finds it compiled.
        """
        if self._usable(args, kwargs):
            self._entry(self._split(args, kwargs)[0], args, kwargs)
        else:
            self._jitted.lower(*args, **kwargs).compile()

    def lower(self, *args, **kwargs):
        """``jax.jit(...).lower`` of the plain function."""
        return self._jitted.lower(*args, **kwargs)

    def _cache_size(self) -> int:
        """Programs held for this function: stored executables in use and the plain jit's own."""
        return len(self._keys) + self._jitted._cache_size()


def jit(fun=None, *, static_argnames=(), key=None):
    """``jax.jit`` whose concrete calls run executables kept on disk (module docstring).

    Used as ``@jit``, ``@functools.partial(jit, static_argnames=(...))`` or
    ``jit(f)``; static arguments are named (``static_argnames``), as in ``jax.jit``.
    ``key``: whatever else the traced program depends on (its repr joins the key),
    needed for a closure, which is stored only with one.
    """
    if fun is None:
        return functools.partial(jit, static_argnames=static_argnames, key=key)
    return _Program(fun, static_argnames, key)
