"""The run pipeline: parameters -> engine -> streaming analysis -> run file.

The paper's protocol (Sec. II):

1. *melt*: ``params.melt`` elastic collisions (alpha = 1, w* = 0) from the start
   lattice at T** = 1/2;
2. ``engine.set_dynamics(restitution, w*, tc)`` with w* = ``params.w_star`` or, if
   None, ``analysis.theory.default_w_star(density, restitution, dimension)``
   (:func:`resolve_w_star`; the formula lives only in analysis.theory);
3. *equilibration*: ``params.equilibration`` collisions;
4. *production*: ``params.production`` collisions, sampled every Delta** and
   handed over in blocks of ``params.block`` samples. Each block goes through
   :class:`granular.streaming.StreamingAnalysis` (VACF of the raw velocities, of the velocities
   relative to the cell flow (3^d subcells) and to the Fourier flow (Eqs. 17-18),
   single-origin MSD (Eq. 11 protocol) and multi-origin FFT MSD, velocity moments
   for a2, the shear-mode diagnostic, T** raw / cell / Fourier) and into the run
   file (:mod:`granular.storage`).

Checkpoints every ``checkpoint_every`` blocks of production (and every
:data:`PIECE` collisions of melt/equilibration) make a run resumable
(:func:`resume`): the resumed file is bit-identical to an uninterrupted one.

JAX must be in float64 before it is first imported: the command line sets
JAX_ENABLE_X64; imported in float32 mode this module raises the analysis error.

Public API (what ``granular sweep`` builds on): :func:`run`, :func:`resume`,
:func:`run_point`, :func:`resolve_w_star`, :func:`default_output_name`,
:class:`RunOptions` (and :class:`granular.streaming.StreamingAnalysis`).
"""
from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

import analysis  # noqa: F401  (raises in float32 mode: see analysis/__init__.py)
from analysis import theory

from . import storage
from .engine import CollapseError, Engine, State
from .engine import kernel as K
from .params import RunParams
from .streaming import FOURIER_PROJECTION, LOCAL_FLOW_CELLS, StreamingAnalysis

#: Collisions between checkpoint opportunities during melt and equilibration.
PIECE = 1_000_000
#: Default: a checkpoint every this many production blocks.
DEFAULT_CHECKPOINT_EVERY = 20


@dataclass(frozen=True)
class RunOptions:
    """How a run is recorded (not physics; stored in /parameters all the same).

    trajectory_every  store positions/images/velocities of every K-th sample (0: none)
    checkpoint_every  checkpoint every K production blocks (0: never; then a killed
                      run cannot be resumed)
    progress          tqdm progress bar on stderr (only when stderr is a TTY)
    compress          repack the finished file with gzip (storage.repack); the data
                      are written uncompressed while the run goes
    """

    trajectory_every: int = 0
    checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY
    progress: bool = True
    compress: bool = True

    def __post_init__(self):
        from .params import ParameterError, _integer

        object.__setattr__(self, "trajectory_every", _integer(
            "trajectory_every", self.trajectory_every, 0, "must be an integer >= 0 (0: no trajectory)"))
        object.__setattr__(self, "checkpoint_every", _integer(
            "checkpoint_every", self.checkpoint_every, 0, "must be an integer >= 0 (0: no checkpoints)"))
        for name in ("progress", "compress"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(name, getattr(self, name), "must be True or False")


def resolve_w_star(params: RunParams) -> tuple:
    """(w*, source): params.w_star ('input') or theory.default_w_star ('theory')."""
    if params.w_star is not None:
        return float(params.w_star), "input"
    return float(theory.default_w_star(params.density, params.restitution, params.dimension)), "theory"


def _count(x: int) -> str:
    """10000000 -> '1e7', 250000 -> '2.5e5', 123457 -> '123457'."""
    x = int(x)
    if x == 0:
        return "0"
    e = int(math.floor(math.log10(x)))
    m = x / 10**e
    if e >= 3 and abs(m - round(m, 2)) < 1e-9:
        ms = f"{m:.2f}".rstrip("0").rstrip(".")
        return f"{ms}e{e}"
    return str(x)


def default_output_name(params: RunParams) -> str:
    """File name derived from the parameters (same parameters -> same name)."""
    name = (f"hcs_N{params.n}_n{params.density:g}_a{params.restitution:g}_d{params.dimension}"
            f"_seed{params.seed}_eq{_count(params.equilibration)}_pr{_count(params.production)}")
    if params.w_star is not None:
        name += f"_w{params.w_star:g}"
    if params.tc > 0:
        name += f"_tc{params.tc:g}"
    return name + ".h5"


# ====================================================================== the run
class _Progress:
    def __init__(self, enabled: bool, total: int, initial: int, phase: str = ""):
        self.bar = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="coll", unit_scale=True, desc=phase,
                            dynamic_ncols=True, smoothing=0.05, file=sys.stderr,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} "
                                       "[{elapsed}<{remaining}, {rate_fmt}{postfix}]")

    def phase(self, name: str) -> None:
        if self.bar is not None:
            self.bar.set_description_str(name)

    def update(self, n: int, temperature: Optional[float] = None) -> None:
        if self.bar is not None:
            self.bar.update(n)
            if temperature is not None:
                self.bar.set_postfix_str(f"T**={temperature:.4g}", refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class _Run:
    """One run in progress (fresh or resumed)."""

    PHASES = ("melt", "equilibration", "production", "done")

    def __init__(self, params, path, options, rf, engine, stream, w_star, phase, counters):
        self.params, self.path, self.options = params, os.fspath(path), options
        self.rf, self.eng, self.stream, self.w_star, self.phase = rf, engine, stream, w_star, phase
        self.samples = int(counters.get("samples", 0))
        self.blocks = int(counters.get("blocks", 0))
        self.engine_seconds = float(counters.get("engine_seconds", 0.0))
        self.engine_collisions = int(counters.get("engine_collisions", 0))
        self.analysis_seconds = float(counters.get("analysis_seconds", 0.0))
        self.analysis_blocks = int(counters.get("analysis_blocks", 0))

    # ----------------------------------------------------------- construction
    @classmethod
    def fresh(cls, params: RunParams, path, options: RunOptions) -> "_Run":
        w_star, source = resolve_w_star(params)
        settings = {"local_flow_cells": LOCAL_FLOW_CELLS, "fourier_projection": FOURIER_PROJECTION,
                    "fourier_include_uniform": True, "vacf_block": params.block,
                    "msd_mode": "fft", "initial_temperature": 0.5}
        rf = storage.RunFile.create(path, params, w_star, source, options.trajectory_every,
                                    options.checkpoint_every, settings)
        eng = Engine(params)
        return cls(params, path, options, rf, eng, StreamingAnalysis(params), w_star, "melt", {})

    @classmethod
    def resumed(cls, path, progress: bool = True) -> "_Run":
        path = os.fspath(path)
        with storage.open_run_file(path) as f:
            if storage.is_complete(f):
                raise storage.RunFileError(f"{path}: already complete, nothing to resume")
            run_id = str(f.attrs["run_id"])
        tree, meta = storage.read_checkpoint(path)
        if meta.get("run_id") != run_id:
            raise storage.RunFileError(f"{storage.checkpoint_path(path)} belongs to another run than {path}")
        rf = storage.RunFile.reopen(path)
        try:
            params = storage.read_params(rf.f)
            pa = rf.f["parameters"].attrs
            options = RunOptions(int(pa["trajectory_every"]), int(pa["checkpoint_every"]), progress)
            pos = tree["positions"]
            positions = {str(n.decode() if isinstance(n, bytes) else n): int(k)
                         for n, k in zip(pos["names"], pos["lengths"])}
            rf.trim(positions, drop=("/analysis/msd_single_origin", "/analysis/engine", "/analysis/results"))
            rf.f.attrs["resumes"] = int(rf.f.attrs.get("resumes", 0)) + 1
            commit, _ = storage.git_commit()
            if commit != rf.f["parameters"].attrs.get("git_commit"):
                rf.f.attrs["resumed_with_git_commit"] = commit
            rf.set_status("running")
            rf.flush()
            state = State(*(np.ascontiguousarray(tree["engine"][k]) for k in State._fields))
            eng = Engine.from_state(params, state, tree.get("driver"))
            stream = StreamingAnalysis.from_checkpoint(params, tree["accumulators"], rf.f)
            run = tree["run"]
            return cls(params, path, options, rf, eng, stream, float(pa["w_star"]), str(run["phase"]), run)
        except Exception:
            rf.close()
            raise

    # ----------------------------------------------------------- checkpoints
    def checkpoint(self) -> None:
        if self.options.checkpoint_every <= 0:
            return
        self.rf.flush()
        storage.fsync_path(self.path)  # the data the checkpoint points to is on disk first
        pos = self.rf.positions()
        names = sorted(pos)
        tree = {
            "engine": {k: np.asarray(v) for k, v in zip(State._fields, self.eng.state)},
            "driver": self.eng.driver_state(),
            "accumulators": self.stream.checkpoint_state(),
            "positions": {"names": np.array(names, dtype=object).astype("S"),
                          "lengths": np.array([pos[n] for n in names], np.int64)},
            "run": {"phase": self.phase, "samples": self.samples, "blocks": self.blocks,
                    "engine_seconds": self.engine_seconds, "engine_collisions": self.engine_collisions,
                    "analysis_seconds": self.analysis_seconds, "analysis_blocks": self.analysis_blocks},
        }
        meta = {"run_id": str(self.rf.f.attrs["run_id"]), "phase": self.phase,
                "collisions": self.eng.collisions,
                "production_collisions": int(self.eng.state.counter[K.PROD_COLLISIONS]) if self.phase == "production" else 0,
                "samples": self.samples, "blocks": self.blocks, "written": storage._now()}
        storage.write_checkpoint(self.path, tree, meta)

    # ----------------------------------------------------------- phases
    def _advance(self, target_total: int, bar: _Progress) -> None:
        """Run until the engine's total collision count reaches target_total."""
        while self.eng.collisions < target_total:
            piece = min(PIECE, target_total - self.eng.collisions)
            t0 = time.perf_counter()
            c0 = self.eng.collisions
            self.eng.run(piece, progress=lambda k: bar.update(k, self.eng.temperature()))
            self.engine_seconds += time.perf_counter() - t0
            self.engine_collisions += self.eng.collisions - c0
            if self.eng.collisions < target_total:
                self.checkpoint()

    def execute(self) -> dict:
        p = self.params
        total = p.melt + p.equilibration + p.production
        done = self.eng.collisions if self.phase != "done" else total
        bar = _Progress(self.options.progress, total, done, self.phase)
        try:
            if self.phase == "melt":
                bar.phase("melt")
                self._advance(p.melt, bar)
                self.eng.set_dynamics(p.restitution, self.w_star, p.tc)
                self.phase = "equilibration"
                self.checkpoint()
            if self.phase == "equilibration":
                bar.phase("equilibration")
                self._advance(p.melt + p.equilibration, bar)
                self.eng.start_production()
                self.phase = "production"
                self.checkpoint()
            if self.phase == "production":
                bar.phase("production")
                self._production(bar)
                self.phase = "done"
            return self._finish()
        except CollapseError as exc:
            self.rf.set_status("collapsed", error=str(exc))
            self.rf.flush()
            raise
        except BaseException as exc:
            if self.rf.f.id.valid:
                self.rf.set_status("interrupted", error=f"{type(exc).__name__}: {exc}")
                self.rf.flush()
            raise
        finally:
            bar.close()
            self.rf.close()

    def _production(self, bar: _Progress) -> None:
        p, eng = self.params, self.eng
        left = p.production - int(eng.state.counter[K.PROD_COLLISIONS])
        if left <= 0:
            return
        # blocks of params.block samples, or smaller chunks for a streamed correlator
        blocks = eng.sample(left, self.stream.chunk, progress=lambda k: bar.update(k), start=False)
        # Block k is analysed (a second thread, StreamingAnalysis.submit) while the engine
        # produces block k+1; its results are then written in order. Before a checkpoint the
        # analysis is awaited first, so the checkpointed engine state ends with that block.
        pending = None
        try:
            while True:
                if pending is not None and self._checkpoint_due(self.blocks + 1):
                    self._store(*pending, bar)
                    pending = None
                t0 = time.perf_counter()
                c0 = eng.collisions
                try:
                    block = next(blocks, None)
                except BaseException:  # e.g. collapse: block k's results are still written
                    if pending is not None:
                        self._store(*pending, bar)
                    raise
                self.engine_seconds += time.perf_counter() - t0
                self.engine_collisions += eng.collisions - c0
                if pending is not None:
                    self._store(*pending, bar)
                    pending = None
                if block is None:
                    break
                pending = (block, self.stream.submit(block))
        finally:
            self.stream.close()

    def _checkpoint_due(self, blocks: int) -> bool:
        """Is a checkpoint written after production block number ``blocks``?"""
        ce = self.options.checkpoint_every * (self.params.block // self.stream.chunk)  # in N_Delta blocks
        return bool(ce) and blocks % ce == 0 \
            and int(self.eng.state.counter[K.PROD_COLLISIONS]) < self.params.production

    def _store(self, block, future, bar: _Progress) -> None:
        """Write one analysed block (waits for its analysis), then checkpoint if due."""
        (per, rows), seconds = future.result()
        self.analysis_seconds += seconds
        self.analysis_blocks += 1
        nb = len(block.time)
        step = np.arange(self.samples, self.samples + nb, dtype=np.int64)
        k_traj = self.options.trajectory_every
        self.rf.append_samples(step, block.time, **per)
        for name, r in rows.items():
            self.rf.append_rows(name, r)
        if k_traj > 0:
            sel = step % k_traj == 0
            if sel.any():
                self.rf.append_frames(step[sel], block.time[sel], block.position[sel],
                                      block.image[sel], block.velocity[sel])
        self.rf.flush()
        self.samples += nb
        self.blocks += 1
        bar.update(0, float(np.mean(block.temperature)))
        if self._checkpoint_due(self.blocks):
            self.checkpoint()

    def _finish(self) -> dict:
        from . import report

        rf, eng = self.rf, self.eng
        arrays, attrs = self.stream.single_origin_group()
        rf.write_group("/analysis/msd_single_origin", arrays, attrs)
        obs = eng.observables()
        cnt = {f"counter_{k}": v for k, v in eng.counters().items()}
        wall = {
            "engine_seconds": self.engine_seconds,
            "collisions_per_second": self.engine_collisions / self.engine_seconds
            if self.engine_seconds > 0 else float("nan"),
            "analysis_seconds": self.analysis_seconds,
            "analysis_seconds_per_block": self.analysis_seconds / self.analysis_blocks
            if self.analysis_blocks else float("nan"),
        }
        rf.write_group("/analysis/engine", attrs={**obs, **cnt, **wall, "w_star": self.w_star,
                                                   "samples": self.samples, "blocks": self.blocks})
        res = report.compute_results(rf.f)
        report.store_results(rf.f, res)
        rf.set_status("complete", complete=True, completed=storage._now())
        if "error" in rf.f.attrs:
            del rf.f.attrs["error"]
        rf.flush()
        rf.close()
        if self.options.compress:
            storage.repack(self.path)
        storage.remove_checkpoint(self.path)
        return res


# ====================================================================== API
def run(params: RunParams, path, options: Optional[RunOptions] = None, force: bool = False) -> dict:
    """Run one state point from scratch into ``path``; returns the report dict.

    An existing ``path`` raises FileExistsError unless ``force``. Raises
    granular.engine.CollapseError on inelastic collapse (the file is left
    incomplete, resumable from its last checkpoint).
    """
    options = options or RunOptions()
    path = os.fspath(path)
    if os.path.exists(path) and not force:
        raise FileExistsError(f"{path} exists (use force=True / --force to overwrite)")
    if force:
        storage.remove_checkpoint(path)
    return _Run.fresh(params, path, options).execute()


def resume(path, progress: bool = True) -> dict:
    """Continue an interrupted run from its last checkpoint; returns the report dict.

    Everything written to the file after that checkpoint is trimmed first, so the
    finished file equals an uninterrupted run's bit for bit (wall-clock metadata aside).
    """
    return _Run.resumed(path, progress).execute()


def run_point(params: RunParams, path, resume: bool = True, force: bool = False,
              options: Optional[RunOptions] = None) -> dict:
    """What a sweep calls per state point: always returns the report dict.

    * no file: run it;
    * a complete file with the same parameters: its results (recomputed from the
      stored pools; nothing is rerun);
    * an interrupted file with the same parameters and a checkpoint: resumed
      (if ``resume``);
    * anything else (other parameters, not resumable): FileExistsError unless
      ``force``, which starts afresh.
    """
    from . import report

    path = os.fspath(path)
    options = options or RunOptions(progress=False)
    if not os.path.exists(path) or force:
        return run(params, path, options, force=True)
    info = storage.file_state(path)
    with storage.open_run_file(path) as f:
        stored = storage.read_params(f)
    if stored != params:
        raise FileExistsError(f"{path} holds a run with other parameters ({stored}); use force=True")
    if info["complete"]:
        return report.results(path)
    if resume and info["resumable"]:
        return globals()["resume"](path, progress=options.progress)
    raise FileExistsError(f"{path} is an incomplete run that cannot be resumed "
                          f"({info['state']}); use force=True to start it again")


def estimate_seconds(params: RunParams, collisions_per_second: float = 3.0e5) -> float:
    """Rough wall time of the engine alone (N = 108: about 3e5 collisions/s on one core)."""
    return (params.melt + params.equilibration + params.production) / collisions_per_second


Callback = Callable[[int], None]
