"""Streaming analysis of a production run: one SampleBlock in, series and pool rows out.

The engine hands the run pipeline (:mod:`granular.run`) blocks of ``params.block``
samples; :class:`StreamingAnalysis` turns each into per-sample series for
/observables and per-block pool rows for /analysis of the run file, and keeps the
few accumulators whose state goes into checkpoints.
"""
from __future__ import annotations

import time
from typing import Optional

import numpy as np

import analysis  # noqa: F401  (raises in float32 mode: see analysis/__init__.py)
from analysis.correlation import block_vacf_components
from analysis.diffusion import SingleOriginMSD, block_msd_fft, msd_from_origin
from analysis.local_flow import (

    cell_relative_velocity,
    fourier_relative_velocity,
    kinetic_temperature,
    shear_mode_ratios,
)
from analysis.observables import VelocityMoments

from .engine import SampleBlock
from .params import RunParams

#: Subcells per side of the cell method (paper: 3^3 = 27).
LOCAL_FLOW_CELLS = 3
#: Eq. (18) as printed (analysis.local_flow.fourier_flow projection='sum').
FOURIER_PROJECTION = "sum"


# ====================================================================== analysis
class StreamingAnalysis:
    """The per-block analysis of a production run (all from the same trajectory).

    Every SampleBlock (params.block = N_Delta samples; the last one may be short)
    gives, through :meth:`compute`:

    * per-sample series for /observables: T** raw, relative to the cell flow
      (3^d subcells) and to the Fourier flow (Eqs. 17-18), collisions, the
      single-origin MSD, the shear-mode ratios;
    * per-block pool rows for /analysis: the diagonal VACF of the raw, cell and
      Fourier velocities (analysis.correlation.block_vacf_components, the
      Futrelle-McGinty estimate of analysis.correlation.VACF), the multi-origin
      FFT MSD (analysis.diffusion.block_msd_fft, as analysis.diffusion.MSD), and
      the velocity moments (analysis.observables.VelocityMoments). A short last
      block is left out of the VACF and MSD pools (as the VACF/MSD accumulators
      drop a partial block) but counts for the moments and the series.

    The pool rows go to the run file as they come, so the pools live in the file,
    not in memory (the VACF/MSD accumulators' ``pool`` stacks its rows with
    jnp.stack, which compiles anew for every pool length). The streamed
    single-origin fit (analysis.diffusion.SingleOriginMSD) and the moments are
    accumulators whose ``state()`` goes into checkpoints.
    """

    VACFS = ("raw", "cell", "fourier")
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
        self.seconds = 0.0
        self.blocks = 0

    def compute(self, block: SampleBlock) -> tuple:
        """Analyse one SampleBlock: (per-sample series, per-block pool rows), NumPy."""
        t0 = time.perf_counter()
        box = self.box
        x, v = block.position, block.velocity
        q = block.unwrapped(box)
        v_cell = cell_relative_velocity(x, v, box, m=LOCAL_FLOW_CELLS)
        v_four = fourier_relative_velocity(x, v, box, projection=FOURIER_PROJECTION)
        if self.origin is None:
            self.origin = q[0].copy()
        self.acc["msd_single"].compute(block.time, q)
        mom = self.acc["moments"].compute(v)
        rows = {"/analysis/moments/pool": mom.pool[-1:], "/analysis/moments/weights": mom.weights[-1:]}
        if len(block.time) == self.block_size:
            for name, vel in (("raw", v), ("cell", v_cell), ("fourier", v_four)):
                rows[f"/analysis/vacf_{name}/pool_components"] = np.asarray(block_vacf_components(vel))[None]
            rows["/analysis/msd/pool"] = np.asarray(block_msd_fft(q))[None]
        series = {
            "temperature": np.asarray(block.temperature, np.float64),
            "temperature_cell": np.asarray(kinetic_temperature(v_cell)),
            "temperature_fourier": np.asarray(kinetic_temperature(v_four)),
            "collisions": np.asarray(block.collisions, np.int64),
            "msd_single_origin": np.asarray(msd_from_origin(q, self.origin)),
            "shear_mode_ratio": np.asarray(shear_mode_ratios(x, v, box)),
        }
        self.seconds += time.perf_counter() - t0
        self.blocks += 1
        return series, rows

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
