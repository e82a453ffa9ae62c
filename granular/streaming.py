"""Streaming analysis of a production run: one SampleBlock in, series and pool rows out.

The engine hands the run pipeline (:mod:`granular.run`) blocks of ``params.block``
samples; :class:`StreamingAnalysis` turns each into per-sample series for
/observables and per-block pool rows for /analysis of the run file, and keeps the
few accumulators whose state goes into checkpoints.

The per-block work is one compiled program (:func:`analysis.block_program.block_program`),
and it can run in a second thread (:meth:`StreamingAnalysis.submit`) while the
engine, whose loop releases the GIL, produces the next block: the run pipeline
hands block k to the analysis and asks the engine for block k+1 before it waits
for block k's results, which are then written in order, so the run file is the
same with and without the overlap. ``GRANULAR_ANALYSIS_THREAD=0`` in the
environment turns the thread off (everything then runs in the caller's thread).
"""

from __future__ import annotations

import os
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Optional

import numpy as np

import analysis  # noqa: F401  (raises in float32 mode: see analysis/__init__.py)
from analysis.block_program import analyse_block
from analysis.diffusion import SingleOriginMSD
from analysis.observables import VelocityMoments

from .engine import SampleBlock
from .params import RunParams

#: Subcells per side of the cell method (paper: 3^3 = 27).
LOCAL_FLOW_CELLS = 3
#: Eq. (18) as printed (analysis.local_flow.fourier_flow projection='sum').
FOURIER_PROJECTION = "sum"
#: Pool-row datasets of the run file, by name of the row in analysis.block_program.ROWS
#: (a row not listed goes to /analysis/<name>/pool).
ROW_DATASETS = {
    "vacf_raw": "/analysis/vacf_raw/pool_components",
    "vacf_cell": "/analysis/vacf_cell/pool_components",
    "vacf_fourier": "/analysis/vacf_fourier/pool_components",
    "msd": "/analysis/msd/pool",
}


def _thread_default() -> bool:
    return os.environ.get("GRANULAR_ANALYSIS_THREAD", "1").strip().lower() not in ("0", "off", "false", "no")


# ====================================================================== analysis
class StreamingAnalysis:
    """The per-block analysis of a production run (all from the same trajectory).

    Every SampleBlock (params.block = N_Delta samples; the last one may be short)
    gives, through :meth:`compute` (or :meth:`submit`, the same in a second thread):

    * per-sample series for /observables: T** raw, relative to the cell flow
      (3^d subcells) and to the Fourier flow (Eqs. 17-18), collisions, the
      single-origin MSD (Eq. 11), the shear-mode ratios;
    * per-block pool rows for /analysis: the diagonal VACF of the raw, cell and
      Fourier velocities (Eq. 13, the Futrelle-McGinty estimate of
      analysis.correlation.VACF), the multi-origin FFT MSD (as
      analysis.diffusion.MSD), and the velocity moments
      (analysis.observables.VelocityMoments). A short last block is left out of
      the VACF and MSD pools (as the VACF/MSD accumulators drop a partial block)
      but counts for the moments and the series.

    All of it is one compiled program per block shape
    (:mod:`analysis.block_program`). The pool rows go to the run file as they
    come, so the pools live in the file, not in memory. The streamed
    single-origin fit (analysis.diffusion.SingleOriginMSD) and the moments are
    accumulators whose ``state()`` goes into checkpoints.

    Attributes
    ----------
    overlap : bool
        Class default for :meth:`submit`: analyse in a second thread
        (``GRANULAR_ANALYSIS_THREAD=0`` turns it off).
    """

    overlap = _thread_default()
    #: state keys of the accumulators that live in the run file, not in the checkpoint
    FILE_ARRAYS = {
        "msd_single": {"time": "/observables/msd_single_origin/time",
                       "msd": "/observables/msd_single_origin/value"},
        "moments": {"pool": "/analysis/moments/pool", "weights": "/analysis/moments/weights"},
    }

    def __init__(self, params: RunParams, accumulators: Optional[dict] = None):
        self.params = params
        self.box = params.box
        self.block_size = params.block
        if accumulators is None:
            d = params.dimension
            accumulators = {"msd_single": SingleOriginMSD(dimension=d),
                            "moments": VelocityMoments(dimension=d)}
        self.acc = accumulators
        origin = self.acc["msd_single"].state()["origin"]
        self.origin = None if origin is None else np.asarray(origin, np.float64)
        self._executor: Optional[ThreadPoolExecutor] = None

    def compute(self, block: SampleBlock) -> tuple:
        """Analyse one SampleBlock: (per-sample series, per-block pool rows), NumPy.

        Parameters
        ----------
        block : SampleBlock
            nb samples of the production run (s*, ℓ, v**).

        Returns
        -------
        series : dict name -> (nb, ...) array, the /observables values of the block.
        rows : dict dataset path -> (1, ...) array, the /analysis rows of the block.
        """
        box = self.box
        q = block.unwrapped(box)
        if self.origin is None:
            self.origin = q[0].copy()
            self.acc["msd_single"] = SingleOriginMSD(
                dimension=self.acc["msd_single"].dimension, origin=self.origin,
                fit_from=self.acc["msd_single"].fit_from)
        nb = len(block.time)
        full = nb == self.block_size
        ser, pool, mom = analyse_block(block.time, block.position, q, block.velocity, box,
                                       self.origin, cells=LOCAL_FLOW_CELLS,
                                       projection=FOURIER_PROJECTION, rows=full)
        so = mom["single_origin"]
        self.acc["msd_single"].add_block_moments(block.time, ser["msd_single_origin"],
                                                 so["y_mean"], so["s_ty"])
        m2, m4 = mom["velocity_moments"]
        moments = self.acc["moments"].add_moments(m2, m4, nb)
        rows = {"/analysis/moments/pool": moments.pool[-1:],
                "/analysis/moments/weights": moments.weights[-1:]}
        for name, row in pool.items():
            rows[ROW_DATASETS.get(name, f"/analysis/{name}/pool")] = np.asarray(row)[None]
        series = {
            "temperature": np.asarray(block.temperature, np.float64),
            "collisions": np.asarray(block.collisions, np.int64),
            **{k: np.asarray(v) for k, v in ser.items()},
        }
        return series, rows

    def submit(self, block: SampleBlock, overlap: Optional[bool] = None) -> Future:
        """Start :meth:`compute` of a block; returns a Future of ((series, rows), seconds).

        With ``overlap`` (default :attr:`overlap`) the block is analysed in one
        worker thread, so the caller can run the engine meanwhile; blocks are
        analysed one after another in the order submitted. Without it the
        analysis is done before this returns. The caller must not change the
        block's arrays until the Future is done.
        """
        use_thread = self.overlap if overlap is None else overlap

        def timed():
            t0 = time.perf_counter()
            out = self.compute(block)
            return out, time.perf_counter() - t0

        if use_thread:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="granular-analysis")
            return self._executor.submit(timed)
        fut: Future = Future()
        try:
            fut.set_result(timed())
        except BaseException as exc:  # the caller's .result() raises it, as from a thread
            fut.set_exception(exc)
        return fut

    def close(self) -> None:
        """Stop the worker thread (waits for a block in progress)."""
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None

    # ------------------------------------------------------------ persistence
    def checkpoint_state(self) -> dict:
        """Every accumulator's state(), less the arrays stored in the run file."""
        out = {}
        for name, acc in self.acc.items():
            st = dict(acc.state())
            for key in self.FILE_ARRAYS.get(name, {}):
                st.pop(key, None)
            out[name] = st
        return out

    @classmethod
    def from_checkpoint(cls, params: RunParams, states: dict, f) -> "StreamingAnalysis":
        """Rebuild from :meth:`checkpoint_state` and the (trimmed) run file ``f``."""
        kinds = {"msd_single": SingleOriginMSD, "moments": VelocityMoments}
        acc = {}
        for name, kind in kinds.items():
            st = dict(states[name])
            for key, path in cls.FILE_ARRAYS[name].items():
                st[key] = f[path][()] if path in f else np.zeros((0,))
            acc[name] = kind.from_state(st)
        return cls(params, acc)

    def single_origin_group(self) -> tuple:
        """(arrays, attrs) of the single-origin MSD moments for /analysis/msd_single_origin."""
        st = self.acc["msd_single"].state()
        arrays = {k: st[k] for k in ("origin", "y_mean", "s_ty")}
        attrs = {k: st[k] for k in ("dimension", "fit_from", "n", "t_mean", "s_tt")}
        return arrays, attrs
