"""Where a block's analysis goes: the one compiled per-block program, whole and by part.

A synthetic block (N particles, d = 3, N_Δ = 1024 samples, uniform positions in the
box of n* = 0.5, Gaussian velocities) goes through analysis.block_program with all of
its tables, then with one part at a time (the other tables emptied before the program
is traced again). Seconds per block, best of 3 after one warm-up call (compilation
excluded). Pin it to one core for the figures of docs/performance.md:

    taskset -c 1 python benchmarks/block_breakdown.py --particles 108 500
"""
from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("JAX_ENABLE_X64", "1")
_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]
sys.path.insert(0, os.path.dirname(_here))

import numpy as np  # noqa: E402

from analysis import block_program as bp  # noqa: E402

CURRENTS = ("current_transverse", "current_longitudinal", "current_transverse_directions",
            "current_wavenumber")


def _block(n: int, nb: int = 1024, d: int = 3, density: float = 0.5, seed: int = 1):
    box = (n / density) ** (1.0 / d)
    rng = np.random.default_rng(seed)
    position = rng.uniform(0.0, box, (nb, n, d))
    velocity = rng.normal(size=(nb, n, d))
    unwrapped = position + 0.01 * rng.normal(size=position.shape)
    return np.arange(nb) * 0.05, position, unwrapped, velocity, box, unwrapped[0]


def _timed(args, series, rows, moments, repeat: int = 3) -> float:
    tables = ((bp.SERIES, series), (bp.ROWS, rows), (bp.MOMENTS, moments))
    saved = [dict(t) for t, _ in tables]
    try:
        for (table, keep), full in zip(tables, saved, strict=True):
            table.clear()
            table.update({k: full[k] for k in (full if keep is None else keep)})
        bp.block_program.cache_clear()
        bp.analyse_block(*args)  # trace and compile
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            bp.analyse_block(*args)
            best = min(best, time.perf_counter() - t0)
        return best
    finally:
        for (table, _), full in zip(tables, saved, strict=True):
            table.clear()
            table.update(full)
        bp.block_program.cache_clear()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--particles", type=int, nargs="+", default=[108, 500])
    args = ap.parse_args(argv)
    parts = {
        "all": (None, None, None),
        "without the currents": (None, [k for k in bp.ROWS if k not in CURRENTS], None),
        "the currents alone": ([], list(CURRENTS), []),
        "raw VACF alone": ([], ["vacf_raw"], []),
        "cell VACF with its flow": ([], ["vacf_cell"], []),
        "Fourier VACF with its flow": ([], ["vacf_fourier"], []),
        "multi-origin MSD": ([], ["msd"], []),
        "per-sample series": (None, [], []),
    }
    for n in args.particles:
        block = _block(n)
        print(f"N = {n}, d = 3, 1024 samples: seconds per block")
        for label, (series, rows, moments) in parts.items():
            print(f"  {label:28s} {_timed(block, series, rows, moments):.3f}", flush=True)


if __name__ == "__main__":
    main()
