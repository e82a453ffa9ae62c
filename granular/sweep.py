"""Parameter sweeps: a grid of state points, one H5MD run file each, run on Dask.

A sweep is described by a TOML file (read with :mod:`tomllib`)::

    [sweep]
    name = "paper"
    directory = "sweeps/paper"     # relative to the working directory; --out overrides
    base_seed = 20020517
    replicas = 1                   # independent runs (seeds) per state point

    [protocol]                     # RunParams fields shared by every point
    dimension = 3
    melt = 100_000
    equilibration = 10_000_000
    production = 10_000_000
    block = 1024

    [run]                          # granular.run.RunOptions fields (how runs are recorded)
    checkpoint_every = 20          # production blocks between checkpoints

    [[grid]]                       # every combination of the listed values
    name = "N108"
    n = [108]
    density = [0.1, 0.25, 0.5, 0.75]
    restitution = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0]

    [[grid]]
    name = "N500"
    n = 500                        # a scalar is a one-element list
    density = [0.25, 0.5]
    restitution = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
    production = 20_000_000        # any protocol key may be overridden per grid block

    [grid.quick]                   # this block's own --quick overrides (after [quick])
    production = 500_000

    [quick]                        # protocol overrides applied by ``--quick``
    equilibration = 50_000
    production = 200_000

Grid keys: ``n``, ``density``, ``restitution``, ``dimension``, ``replicas`` and any
RunParams protocol field. A point that appears in two grid blocks is run once (it
is an error if the two blocks give it different protocols).

Seeds (the rule, reproducible and independent of the rest of the grid)
---------------------------------------------------------------------
Every point gets the seed

    child = numpy.random.SeedSequence(base_seed, spawn_key=(d, N, round(1e6 n*), round(1e6 alpha), replica))
    seed  = int(child.generate_state(1, numpy.uint32)[0])

``SeedSequence(base_seed).spawn(k)`` makes exactly such children, with spawn keys
``(0,) ... (k-1,)``; here the key is the point itself instead of its position in
a list, so adding or removing points never changes the seed of another point,
and the same point in two sweeps with the same base seed gets the same seed.
:func:`point_seed` implements it.

Sweep directory layout
----------------------
::

    SWEEP_DIR/
      config.toml          the TOML the sweep was (last) started with
      sweep.json           manifest: name, base seed, seed rule, points (key, params, file)
      runs/<key>.h5        one H5MD run file per point (granular.run.run_point)
      runs/<key>.h5.ckpt   its checkpoint while it runs (granular.storage)
      results/<key>.json   per finished point: params, seed, analysis dict, wall time
      errors.json          failed points: {key: {params, error_type, message, traceback, ...}}
      results.json         all finished points' records (rewritten after every point)
      results.csv          the results table (granular table)
      timing.json          wall time, workers and load average of every `granular sweep` run
      figures/             granular figures
      runs/superseded/     old files of points whose parameters changed (never deleted)
      calibration.json     optional: warm rates (benchmarks/paper_sweep.py --calibrate)
      notes.md             optional: included verbatim in docs/results.md (granular report-md)

A point is *finished* when ``results/<key>.json`` exists with the same parameters
and its run file exists: a rerun skips it. If the config changed a finished
point's parameters (e.g. more collisions), its old run file, checkpoint and record
are moved to ``runs/superseded/`` (never deleted) and the point runs again. Every other point is (re)submitted as
``run_point(params, path, resume=True)``, so an interrupted one resumes from its
checkpoint. A point that raises (inelastic collapse, bad parameters, a dead
worker) is written to ``errors.json`` and the others go on; a later rerun tries it
again (``retry_failed=False`` skips it) and removes its entry on success.

Execution: a Dask ``distributed`` cluster. By default a ``LocalCluster`` of
``workers`` single-threaded worker processes (default: all cores); with
``scheduler="tcp://host:8786"`` the same tasks go to an existing cluster, whose
workers must see the sweep directory (shared file system) and have ``granular``
installed. ``serial=True`` runs the points one after the other in this process.
"""
from __future__ import annotations

import csv
import dataclasses
import datetime as _dt
import io
import json
import math
import os
import socket
import sys
import time
import tomllib
import traceback
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Optional

import numpy as np

from .params import QUICK_PROTOCOL, ParameterError, RunParams

__all__ = [
    "SweepConfigError",
    "SweepPoint",
    "SweepConfig",
    "load_config",
    "parse_config",
    "point_key",
    "point_seed",
    "plan_sweep",
    "run_sweep",
    "execute_point",
    "load_records",
    "load_errors",
    "results_table",
    "format_table",
    "write_table_csv",
    "TABLE_COLUMNS",
    "DEFAULT_QUICK",
]

#: Protocol fields a TOML file may set ([protocol], [[grid]], [quick]).
PROTOCOL_KEYS = ("dimension", "melt", "equilibration", "production", "sample_interval",
                 "block", "w_star", "tc")
GRID_AXES = ("n", "density", "restitution", "dimension")
#: ``--quick`` overrides when the config has no [quick] table.
DEFAULT_QUICK = QUICK_PROTOCOL

RUNS, RESULTS, ERRORS, MANIFEST = "runs", "results", "errors.json", "sweep.json"


class SweepConfigError(ValueError):
    """A sweep TOML file that cannot be used (the message says which key)."""


# ----------------------------------------------------------------- points and seeds
def _key_ints(n: int, density: float, restitution: float, dimension: int, replica: int):
    return (int(dimension), int(n), int(round(1e6 * float(density))),
            int(round(1e6 * float(restitution))), int(replica))


def point_seed(base_seed: int, n: int, density: float, restitution: float,
               dimension: int = 3, replica: int = 0) -> int:
    """The seed of one state point (module docstring): a uint32 drawn from
    ``SeedSequence(base_seed, spawn_key=(d, N, round(1e6 n*), round(1e6 alpha), replica))``."""
    child = np.random.SeedSequence(int(base_seed),
                                   spawn_key=_key_ints(n, density, restitution, dimension, replica))
    return int(child.generate_state(1, np.uint32)[0])


def point_key(n: int, density: float, restitution: float, dimension: int = 3, replica: int = 0) -> str:
    """File-system-safe name of a point, e.g. ``d3_N108_n0.2500_a0.700_r0``."""
    return f"d{int(dimension)}_N{int(n)}_n{float(density):.4f}_a{float(restitution):.3f}_r{int(replica)}"


@dataclass(frozen=True)
class SweepPoint:
    """One run of the sweep: its key, group (grid block), replica index and parameters.

    ``params`` is None when the TOML values are not valid RunParams; ``error`` then
    says why (the point is recorded as failed, the others run).
    """

    key: str
    group: str
    replica: int
    params: Optional[RunParams]
    raw: Dict[str, Any]
    error: Optional[str] = None

    @property
    def filename(self) -> str:
        return f"{self.key}.h5"

    @property
    def cost(self) -> float:
        """Relative cost used to order the tasks (collisions; the largest go first)."""
        if self.params is None:
            return 0.0
        p = self.params
        return float(p.melt + p.equilibration + p.production)

    def params_dict(self) -> Optional[dict]:
        return None if self.params is None else self.params.to_dict()


@dataclass
class SweepConfig:
    name: str
    directory: str
    base_seed: int
    points: List[SweepPoint]
    run_options: Dict[str, Any] = field(default_factory=dict)
    quick: bool = False
    source: str = ""          # the TOML text
    path: Optional[str] = None

    @property
    def valid_points(self) -> List[SweepPoint]:
        return [p for p in self.points if p.params is not None]


def _as_list(name, value):
    if isinstance(value, list):
        if not value:
            raise SweepConfigError(f"grid key {name!r} is an empty list")
        return value
    return [value]


def parse_config(text: str, quick: bool = False, path: Optional[str] = None) -> SweepConfig:
    """Parse the TOML text of a sweep (module docstring). ``quick`` applies [quick]."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepConfigError(f"{path or 'config'}: not valid TOML: {exc}") from None
    unknown = set(doc) - {"sweep", "protocol", "run", "grid", "quick"}
    if unknown:
        raise SweepConfigError(f"unknown top-level table(s) {sorted(unknown)}; allowed: "
                               "[sweep], [protocol], [run], [[grid]], [quick]")
    head = dict(doc.get("sweep", {}))
    for k in set(head) - {"name", "directory", "base_seed", "replicas"}:
        raise SweepConfigError(f"[sweep] has unknown key {k!r}")
    name = str(head.get("name", Path(path).stem if path else "sweep"))
    directory = str(head.get("directory", f"sweeps/{name}"))
    base_seed = head.get("base_seed", 0)
    if isinstance(base_seed, bool) or not isinstance(base_seed, int) or base_seed < 0:
        raise SweepConfigError(f"[sweep] base_seed={base_seed!r} must be an integer >= 0")
    replicas = head.get("replicas", 1)

    protocol = dict(doc.get("protocol", {}))
    for k in protocol:
        if k not in PROTOCOL_KEYS:
            raise SweepConfigError(f"[protocol] has unknown key {k!r}; allowed: {', '.join(PROTOCOL_KEYS)}")
    quick_over = dict(doc.get("quick", DEFAULT_QUICK))
    for k in quick_over:
        if k not in PROTOCOL_KEYS:
            raise SweepConfigError(f"[quick] has unknown key {k!r}; allowed: {', '.join(PROTOCOL_KEYS)}")
    run_options = dict(doc.get("run", {}))

    grids = doc.get("grid", [])
    if isinstance(grids, dict):
        grids = [grids]
    if not grids:
        raise SweepConfigError("the config has no [[grid]] block: nothing to run")

    points: Dict[str, SweepPoint] = {}
    for gi, grid in enumerate(grids):
        grid = dict(grid)
        gname = str(grid.pop("name", f"grid{gi}"))
        reps = grid.pop("replicas", replicas)
        if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
            raise SweepConfigError(f"[[grid]] {gname!r}: replicas={reps!r} must be an integer >= 1")
        axes = {}
        for k in ("n", "density", "restitution"):
            if k not in grid:
                raise SweepConfigError(f"[[grid]] {gname!r} needs the key {k!r}")
            axes[k] = _as_list(k, grid.pop(k))
        axes["dimension"] = _as_list("dimension", grid.pop("dimension", protocol.get("dimension", 3)))
        grid_quick = grid.pop("quick", {})
        if not isinstance(grid_quick, dict) or any(k not in PROTOCOL_KEYS for k in grid_quick):
            raise SweepConfigError(f"[[grid]] {gname!r}: [grid.quick] must be a table of protocol keys "
                                   f"({', '.join(PROTOCOL_KEYS)})")
        over = {}
        for k in list(grid):
            if k not in PROTOCOL_KEYS:
                raise SweepConfigError(
                    f"[[grid]] {gname!r} has unknown key {k!r}; allowed: name, replicas, "
                    f"{', '.join(GRID_AXES)}, {', '.join(PROTOCOL_KEYS)}")
            over[k] = grid.pop(k)
        proto = {k: v for k, v in protocol.items() if k != "dimension"}
        proto.update(over)
        if quick:
            proto.update({k: v for k, v in quick_over.items() if k != "dimension"})
            proto.update({k: v for k, v in grid_quick.items() if k != "dimension"})
        for n, rho, alpha, d in product(axes["n"], axes["density"], axes["restitution"], axes["dimension"]):
            for r in range(reps):
                raw = dict(proto, n=n, density=rho, restitution=alpha, dimension=d)
                try:
                    key = point_key(n, rho, alpha, d, r)
                    raw["seed"] = point_seed(base_seed, n, rho, alpha, d, r)
                except (TypeError, ValueError) as exc:
                    raise SweepConfigError(f"[[grid]] {gname!r}: bad value in n={n!r}, density={rho!r}, "
                                           f"restitution={alpha!r}, dimension={d!r}: {exc}") from None
                try:
                    params, err = RunParams(**raw), None
                except ParameterError as exc:
                    params, err = None, f"ParameterError: {exc}"
                except TypeError as exc:
                    params, err = None, f"TypeError: {exc}"
                pt = SweepPoint(key=key, group=gname, replica=r, params=params, raw=raw, error=err)
                if key in points:
                    old = points[key]
                    if old.raw != pt.raw:
                        raise SweepConfigError(
                            f"point {key} appears in grid blocks {old.group!r} and {gname!r} "
                            "with different protocols")
                    continue
                points[key] = pt
    return SweepConfig(name=name + ("-quick" if quick else ""),
                       directory=directory + ("-quick" if quick else ""),
                       base_seed=base_seed, points=list(points.values()), run_options=run_options,
                       quick=quick, source=text, path=path)


def load_config(path, quick: bool = False) -> SweepConfig:
    """Read a sweep TOML file (see the module docstring)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SweepConfigError(f"cannot read the sweep config {path}: {exc}") from None
    return parse_config(text, quick=quick, path=str(path))


# --------------------------------------------------------------------- bookkeeping
def _jsonable(x):
    """Analysis dicts → JSON: NumPy/JAX scalars and arrays, NamedTuples, NaN kept as NaN."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if hasattr(x, "_asdict"):
        return _jsonable(x._asdict())
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (str, bool)) or x is None:
        return x
    if isinstance(x, (int, float)):
        return x
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, np.generic):
        return x.item()
    if hasattr(x, "__array__"):
        a = np.asarray(x)
        return a.item() if a.ndim == 0 else a.tolist()
    return str(x)


def _write_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "w") as fh:
        json.dump(_jsonable(obj), fh, indent=1, sort_keys=False)
        fh.write("\n")
    os.replace(tmp, path)


def _read_json(path: Path, default):
    try:
        with open(path) as fh:
            return json.load(fh)
    except FileNotFoundError:
        return default
    except (OSError, json.JSONDecodeError):
        return default


def _load_average():
    try:
        return list(os.getloadavg())
    except OSError:  # pragma: no cover - not on every platform
        return None


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def load_records(sweep_dir) -> List[dict]:
    """Every finished point's record (``results/<key>.json``), sorted by (d, N, n*, alpha, replica)."""
    d = Path(sweep_dir) / RESULTS
    recs = []
    for f in sorted(d.glob("*.json")) if d.is_dir() else []:
        r = _read_json(f, None)
        if isinstance(r, dict) and r.get("status") == "ok":
            recs.append(r)

    def order(r):
        p = r.get("params", {})
        return (p.get("dimension", 3), p.get("n", 0), p.get("density", 0.0),
                p.get("restitution", 0.0), r.get("replica", 0))

    return sorted(recs, key=order)


def load_errors(sweep_dir) -> Dict[str, dict]:
    return _read_json(Path(sweep_dir) / ERRORS, {})


def _finished(sweep_dir: Path, pt: SweepPoint) -> bool:
    rec = _read_json(sweep_dir / RESULTS / f"{pt.key}.json", None)
    if not isinstance(rec, dict) or rec.get("status") != "ok":
        return False
    if rec.get("params") != _jsonable(pt.params_dict()):
        return False
    return (sweep_dir / RUNS / pt.filename).exists()


def _superseded(sweep_dir: Path, pt: SweepPoint) -> bool:
    """A finished record whose parameters differ from the point's (the config changed)."""
    rec = _read_json(sweep_dir / RESULTS / f"{pt.key}.json", None)
    return isinstance(rec, dict) and rec.get("params") != _jsonable(pt.params_dict())


def _move_aside(sweep_dir: Path, pt: SweepPoint) -> Optional[Path]:
    """Move the run file, checkpoint and record of a superseded point to runs/superseded/."""
    stamp = _dt.datetime.now().strftime("%Y%m%dT%H%M%S")
    dest = sweep_dir / RUNS / "superseded"
    moved = None
    for src in (sweep_dir / RUNS / pt.filename, sweep_dir / RUNS / (pt.filename + ".ckpt"),
                sweep_dir / RESULTS / f"{pt.key}.json"):
        if src.exists():
            dest.mkdir(parents=True, exist_ok=True)
            target = dest / f"{src.name}.{stamp}"
            os.replace(src, target)
            moved = moved or target
    return moved


def plan_sweep(config: SweepConfig, sweep_dir=None, retry_failed: bool = True) -> Dict[str, List[SweepPoint]]:
    """Sort the points into ``done`` (skipped), ``todo`` (new or resumed), ``failed``
    (failed before and not retried) and ``invalid`` (bad parameters)."""
    sweep_dir = Path(sweep_dir or config.directory)
    errors = load_errors(sweep_dir)
    out = {"done": [], "todo": [], "failed": [], "invalid": []}
    for pt in config.points:
        if pt.params is None:
            out["invalid"].append(pt)
        elif _finished(sweep_dir, pt):
            out["done"].append(pt)
        elif not retry_failed and pt.key in errors:
            out["failed"].append(pt)
        else:
            out["todo"].append(pt)
    return out


# ------------------------------------------------------------------------ the task
def _default_point_function(params: RunParams, path: str, resume: bool = True, **run_options):
    """``granular.run.run_point`` with the [run] table as its RunOptions (no progress bar)."""
    from .run import RunOptions, run_point  # the run pipeline (imports JAX and Numba)

    options = RunOptions(**{"progress": False, **run_options})
    return run_point(params, path, resume=resume, options=options)


def execute_point(params: dict, path: str, run_options: Optional[dict] = None,
                  point_function: Optional[Callable] = None) -> dict:
    """Run (or resume) one point on whichever process this lands on; never raises.

    Returns ``{"status": "ok", "result": <analysis dict>, ...}`` or
    ``{"status": "error", "error_type", "message", "traceback", ...}``.
    """
    os.environ.setdefault("JAX_ENABLE_X64", "1")
    t0 = time.perf_counter()
    info = {"host": socket.gethostname(), "pid": os.getpid(), "started_at": _now()}
    try:
        try:
            import jax

            jax.config.update("jax_enable_x64", True)
        except ImportError:  # pragma: no cover - jax is a dependency
            pass
        fn = point_function or _default_point_function
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        result = fn(RunParams(**params), path, resume=True, **(run_options or {}))
        info.update(status="ok", result=_jsonable(result))
    except BaseException as exc:  # noqa: BLE001 - a failing point must not stop the sweep
        if isinstance(exc, KeyboardInterrupt):
            raise
        info.update(status="error", error_type=type(exc).__name__, message=str(exc),
                    traceback=traceback.format_exc())
    info["wall_time"] = time.perf_counter() - t0
    info["finished_at"] = _now()
    return info


# ----------------------------------------------------------------------- the sweep
@dataclass
class SweepSummary:
    directory: str
    total: int
    skipped: int
    ran: int
    failed: Dict[str, str]
    wall_time: float
    workers: int

    def __str__(self) -> str:
        ok = self.ran - len(self.failed)
        s = (f"sweep {self.directory}: {self.total} points, {self.skipped} already done, "
             f"{ok} finished now, {len(self.failed)} failed ({self.wall_time:.1f} s on {self.workers} worker(s))")
        for k, msg in self.failed.items():
            s += f"\n  FAILED {k}: {msg}"
        return s


def _write_manifest(sweep_dir: Path, config: SweepConfig) -> None:
    _write_json(sweep_dir / MANIFEST, {
        "name": config.name,
        "config": config.path,
        "quick": config.quick,
        "base_seed": config.base_seed,
        "seed_rule": "SeedSequence(base_seed, spawn_key=(d, N, round(1e6*density), "
                     "round(1e6*restitution), replica)).generate_state(1, uint32)[0]",
        "run_options": config.run_options,
        "written_at": _now(),
        "points": [{"key": p.key, "group": p.group, "replica": p.replica, "file": f"{RUNS}/{p.filename}",
                    "params": p.params_dict() if p.params is not None else p.raw, "error": p.error}
                   for p in config.points],
    })
    (sweep_dir / "config.toml").write_text(config.source)


class _Book:
    """The client-side record keeping: results/<key>.json, errors.json, results.json."""

    def __init__(self, sweep_dir: Path, config: SweepConfig):
        self.dir = sweep_dir
        self.config = config
        self.errors = load_errors(sweep_dir)

    def ok(self, pt: SweepPoint, info: dict) -> None:
        rec = {"key": pt.key, "group": pt.group, "replica": pt.replica,
               "file": f"{RUNS}/{pt.filename}", "params": pt.params_dict(),
               **{k: v for k, v in info.items() if k != "traceback"}}
        _write_json(self.dir / RESULTS / f"{pt.key}.json", rec)
        if self.errors.pop(pt.key, None) is not None:
            _write_json(self.dir / ERRORS, self.errors)

    def failed(self, pt: SweepPoint, info: dict) -> None:
        self.errors[pt.key] = {"key": pt.key, "group": pt.group, "file": f"{RUNS}/{pt.filename}",
                               "params": pt.params_dict() if pt.params is not None else pt.raw, **info}
        _write_json(self.dir / ERRORS, self.errors)

    def summary(self) -> None:
        _write_json(self.dir / "results.json", load_records(self.dir))


def _local_cluster(workers: int):
    from distributed import LocalCluster

    # One thread per worker; keep JAX/XLA, BLAS and Numba from oversubscribing the cores.
    for k, v in {"JAX_ENABLE_X64": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                 "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1",
                 "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"}.items():
        os.environ.setdefault(k, v)
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                        dashboard_address=":0", silence_logs=40)


def run_sweep(config: SweepConfig, sweep_dir=None, scheduler: Optional[str] = None,
              workers: Optional[int] = None, serial: bool = False, retry_failed: bool = True,
              progress: bool = True, point_function: Optional[Callable] = None,
              client=None, write_table: bool = True) -> SweepSummary:
    """Run every unfinished point of ``config`` (module docstring); returns a summary.

    scheduler : address of an existing Dask scheduler (``tcp://host:8786``);
    workers : LocalCluster size (default: the machine's cores); serial : no Dask;
    client : an existing ``distributed.Client`` to use (tests);
    point_function : replaces ``granular.run.run_point`` (same signature; must be
    picklable for Dask).
    """
    t0 = time.perf_counter()
    load0 = _load_average()
    sweep_dir = Path(sweep_dir or config.directory)
    (sweep_dir / RUNS).mkdir(parents=True, exist_ok=True)
    (sweep_dir / RESULTS).mkdir(exist_ok=True)
    _write_manifest(sweep_dir, config)
    for pt in config.valid_points:
        if _superseded(sweep_dir, pt):
            moved = _move_aside(sweep_dir, pt)
            print(f"{pt.key}: parameters changed since its last run; old files moved to {moved.parent}",
                  file=sys.stderr)
    book = _Book(sweep_dir, config)
    plan = plan_sweep(config, sweep_dir, retry_failed=retry_failed)
    failed: Dict[str, str] = {}
    for pt in plan["invalid"]:
        book.failed(pt, {"status": "error", "error_type": "ParameterError", "message": pt.error,
                         "finished_at": _now()})
        failed[pt.key] = pt.error
    todo = sorted(plan["todo"], key=lambda p: (-p.cost, -p.params.n, p.key))
    total = len(config.points)
    skipped = len(plan["done"]) + len(plan["failed"])

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, initial=skipped + len(plan["invalid"]), unit="point",
                   desc=config.name, dynamic_ncols=True, file=sys.stderr)

    def record(pt: SweepPoint, info: dict) -> None:
        if info.get("status") == "ok":
            book.ok(pt, info)
        else:
            book.failed(pt, info)
            failed[pt.key] = f"{info.get('error_type')}: {info.get('message')}"
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"failed={len(failed)} last={pt.key}", refresh=True)

    def path_of(pt):
        return str((sweep_dir / RUNS / pt.filename).resolve())

    n_workers = 1
    try:
        if serial or not todo:
            for pt in todo:
                record(pt, execute_point(pt.params_dict(), path_of(pt), config.run_options, point_function))
        else:
            from distributed import Client, as_completed

            own_client = own_cluster = None
            if client is None:
                if scheduler:
                    client = own_client = Client(scheduler)
                else:
                    own_cluster = _local_cluster(workers or os.cpu_count() or 1)
                    client = own_client = Client(own_cluster)
            try:
                n_workers = len(client.scheduler_info().get("workers", {})) or (workers or 1)
                futures = {}
                for pt in todo:
                    fut = client.submit(execute_point, pt.params_dict(), path_of(pt), config.run_options,
                                        point_function, key=f"granular-{config.name}-{pt.key}",
                                        pure=False, priority=int(pt.cost // 1000))
                    futures[fut.key] = (fut, pt)
                for fut in as_completed([f for f, _ in futures.values()]):
                    pt = futures[fut.key][1]
                    try:
                        info = fut.result()
                    except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker
                        info = {"status": "error", "error_type": type(exc).__name__, "message": str(exc),
                                "traceback": traceback.format_exc(), "finished_at": _now()}
                    record(pt, info)
            finally:
                if own_client is not None:
                    own_client.close()
                if own_cluster is not None:
                    own_cluster.close()
    finally:
        if bar is not None:
            bar.close()
        book.summary()
        if write_table:
            try:
                write_table_csv(sweep_dir)
            except Exception as exc:  # noqa: BLE001 - never lose the sweep over the table
                print(f"warning: could not write {sweep_dir / 'results.csv'}: {exc}", file=sys.stderr)
    summary = SweepSummary(directory=str(sweep_dir), total=total, skipped=skipped,
                           ran=len(todo) + len(plan["invalid"]), failed=failed,
                           wall_time=time.perf_counter() - t0, workers=n_workers if not serial else 1)
    timing = _read_json(sweep_dir / "timing.json", {"runs": []})
    timing["runs"].append({"finished_at": _now(), "wall_time": summary.wall_time, "workers": summary.workers,
                           "points_run": summary.ran, "points_skipped": skipped, "failed": len(failed),
                           "serial": bool(serial), "scheduler": scheduler, "host": socket.gethostname(),
                           "cpu_count": os.cpu_count(), "load_average_start": load0,
                           "load_average_end": _load_average()})
    _write_json(sweep_dir / "timing.json", timing)
    return summary


# ---------------------------------------------------------------------- the table
#: (column, header, format) of the results table, in order.
TABLE_COLUMNS = [
    ("N", "N", "d"),
    ("density", "n*", ".2f"),
    ("restitution", "alpha", ".2f"),
    ("replica", "rep", "d"),
    ("seed", "seed", "d"),
    ("collisions", "collisions", "d"),
    ("temperature", "T**", ".4f"),
    ("cooling_ratio", "zeta/zeta_E", ".3f"),
    ("a2", "a2", ".4f"),
    ("D_green_kubo", "D_GK", ".5g"),
    ("D_green_kubo_error", "+-", ".2g"),
    ("D_einstein", "D_Ein", ".5g"),
    ("D_einstein_error", "+-", ".2g"),
    ("D_enskog", "D_E", ".5g"),
    ("D_over_D_enskog", "D/D_E", ".4f"),
    ("D_over_D_enskog_error", "+-", ".2g"),
    ("einstein_over_gk", "Ein/GK", ".3f"),
    ("D_cell_over_D_enskog", "cell/D_E", ".4f"),
    ("D_fourier_over_D_enskog", "four/D_E", ".4f"),
    ("temperature_cell", "T_cell", ".4f"),
    ("temperature_fourier", "T_four", ".4f"),
    ("L_over_Lc", "L/Lc", ".3f"),
    ("shear_mode_energy", "shear R", ".3g"),
    ("flag", "flag", "s"),
]


def _num(x):
    if x is None:
        return float("nan")
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def _first(res: dict, *names, default=None):
    """The first of ``names`` present in the analysis dict (tolerates renamed keys;
    ``a.b`` looks into a nested dict)."""
    for name in names:
        cur = res
        for part in name.split("."):
            if isinstance(cur, dict) and part in cur:
                cur = cur[part]
            else:
                cur = None
                break
        if cur is not None:
            return cur
    return default


def row_from_record(rec: dict) -> dict:
    """One table row (plain floats/ints/strings) from a finished point's record."""
    res = rec.get("result") or {}
    p = rec.get("params") or {}
    d_gk = _num(_first(res, "D_green_kubo"))
    d_gk_err = _num(_first(res, "D_green_kubo_error"))
    d_e = _num(_first(res, "D_enskog"))
    ratio = _num(_first(res, "D_over_D_enskog"))
    if math.isnan(ratio) and d_e > 0:
        ratio = d_gk / d_e
    ratio_err = _num(_first(res, "D_over_D_enskog_error"))
    if math.isnan(ratio_err) and d_e > 0:
        ratio_err = d_gk_err / d_e
    d_ein = _num(_first(res, "D_einstein"))
    zeta, zeta_e = _num(_first(res, "cooling_rate")), _num(_first(res, "cooling_rate_enskog"))
    cell_ratio = _num(_first(res, "D_over_D_enskog_cell", "D_cell_over_D_enskog"))
    if math.isnan(cell_ratio):
        dc, dce = _num(_first(res, "D_green_kubo_cell")), _num(_first(res, "D_enskog_cell"))
        cell_ratio = dc / dce if dce > 0 else float("nan")
    four_ratio = _num(_first(res, "D_over_D_enskog_fourier", "D_fourier_over_D_enskog"))
    if math.isnan(four_ratio):
        df, dfe = _num(_first(res, "D_green_kubo_fourier")), _num(_first(res, "D_enskog_fourier"))
        four_ratio = df / dfe if dfe > 0 else float("nan")
    shear = _num(_first(res, "shear_mode_energy"))
    l_lc = _num(_first(res, "L_over_Lc"))
    flags = []
    if shear > 3.0:
        flags.append("SHEAR")
    elif shear >= 1.5:
        flags.append("shear+")
    if l_lc > 1.0:
        flags.append("L>Lc")
    return {
        "key": rec.get("key"),
        "N": int(p.get("n", res.get("n", 0))),
        "dimension": int(p.get("dimension", res.get("dimension", 3))),
        "density": float(p.get("density", res.get("density", float("nan")))),
        "restitution": float(p.get("restitution", res.get("restitution", float("nan")))),
        "replica": int(rec.get("replica", 0)),
        "seed": int(p.get("seed", res.get("seed", -1))),
        "collisions": int(_num(_first(res, "collisions", default=p.get("production", 0))) or 0),
        "temperature": _num(_first(res, "temperature")),
        "cooling_ratio": zeta / zeta_e if zeta_e > 0 else float("nan"),
        "a2": _num(_first(res, "a2")),
        "D_green_kubo": d_gk,
        "D_green_kubo_error": d_gk_err,
        "D_einstein": d_ein,
        "D_einstein_error": _num(_first(res, "D_einstein_error")),
        "D_enskog": d_e,
        "D_over_D_enskog": ratio,
        "D_over_D_enskog_error": ratio_err,
        "einstein_over_gk": d_ein / d_gk if d_gk > 0 else float("nan"),
        "D_cell_over_D_enskog": cell_ratio,
        "D_fourier_over_D_enskog": four_ratio,
        "temperature_cell": _num(_first(res, "temperature_cell")),
        "temperature_fourier": _num(_first(res, "temperature_fourier")),
        "L_over_Lc": l_lc,
        "shear_mode_energy": shear,
        "flag": " ".join(flags),
        "wall_time": _num(rec.get("wall_time")),
        "collisions_per_second": _num(_first(res, "collisions_per_second")),
    }


def results_table(sweep_dir) -> List[dict]:
    """The results table: one row per finished point (see :data:`TABLE_COLUMNS`)."""
    return [row_from_record(r) for r in load_records(sweep_dir)]


def _fmt(v, spec: str) -> str:
    if v is None:
        return ""
    if spec == "s":
        return str(v)
    if spec == "d":
        try:
            return str(int(v))
        except (TypeError, ValueError):
            return "nan"
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return "nan" if math.isnan(f) else format(f, spec)


def format_table(rows: Iterable[dict], columns=None) -> str:
    """Fixed-width text table of ``rows`` (all of :data:`TABLE_COLUMNS` by default)."""
    cols = [c for c in TABLE_COLUMNS if columns is None or c[0] in columns]
    cells = [[h for _, h, _ in cols]] + [[_fmt(r.get(k), f) for k, _, f in cols] for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(cols))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def write_table_csv(sweep_dir, path=None) -> Path:
    """Write the results table as CSV (default ``SWEEP_DIR/results.csv``); returns the path."""
    rows = results_table(sweep_dir)
    path = Path(path) if path is not None else Path(sweep_dir) / "results.csv"
    keys = ["key"] + [k for k, _, _ in TABLE_COLUMNS] + ["dimension", "wall_time", "collisions_per_second"]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k) for k in keys})
    path.write_text(buf.getvalue())
    return path
