"""Seconds per production block: the separate per-function analysis against the one compiled program.

The per-block analysis of :class:`granular.streaming.StreamingAnalysis` on a
synthetic block (uniform positions, Maxwellian velocities; the numbers do not
depend on the values), timed two ways in the same process, after one warm-up
call each (compilation excluded; it is reported apart):

* ``separate``: the public functions one by one, with NumPy conversions between
  them (the analysis of a block before analysis.block_program);
* ``program``: :func:`analysis.block_program.analyse_block`, one XLA program.

    python benchmarks/block_compare.py --particles 108 500 4000 --block 1024 --repeat 3 [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]
sys.path.insert(0, os.path.dirname(_here))

import granular  # noqa: E402,F401  (configures JAX: float64, compilation cache)
import jax  # noqa: E402
import numpy as np  # noqa: E402

from analysis.block_program import analyse_block  # noqa: E402
from analysis.correlation import block_vacf_components  # noqa: E402
from analysis.diffusion import block_msd_fft, msd_from_origin  # noqa: E402
from analysis.local_flow import (  # noqa: E402
    cell_relative_velocity,
    fourier_relative_velocity,
    kinetic_temperature,
    shear_mode_ratios,
)
from analysis.observables import velocity_moments  # noqa: E402


def separate(t, x, q, v, box, origin):
    """The block analysis as a dozen separate calls (the path before the compiled program)."""
    v_cell = cell_relative_velocity(x, v, box, m=3)
    v_four = fourier_relative_velocity(x, v, box, projection="sum")
    dq = q - origin
    sd = np.einsum("tnd,tnd->tn", dq, dq)
    ym = sd.mean(axis=0)
    sty = (t - t.mean()) @ (sd - ym)
    m2, m4 = velocity_moments(v)
    out = {"m": np.array([float(np.mean(m2)), float(np.mean(m4))]), "ym": ym, "sty": sty}
    for name, vel in (("raw", v), ("cell", v_cell), ("fourier", v_four)):
        out[name] = np.asarray(block_vacf_components(vel))
    out["msd"] = np.asarray(block_msd_fft(q))
    out["Tc"] = np.asarray(kinetic_temperature(v_cell))
    out["Tf"] = np.asarray(kinetic_temperature(v_four))
    out["so"] = np.asarray(msd_from_origin(q, origin))
    out["shear"] = np.asarray(shear_mode_ratios(x, v, box))
    return out


def block(n, nb, d=3, density=0.5, seed=0):
    rng = np.random.default_rng(seed)
    box = (n / density) ** (1.0 / d)
    x = rng.uniform(0, box, (nb, n, d))
    v = rng.normal(scale=np.sqrt(0.5), size=(nb, n, d))
    img = rng.integers(-2, 3, (nb, n, d))
    t = 0.0441 * np.arange(nb)
    return t, x, x + img * box, v, box, (x[0] + img[0] * box)


def timed(fn, repeat):
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return first, best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--particles", type=int, nargs="+", default=[108, 500, 4000])
    ap.add_argument("--block", type=int, default=1024)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", help="write the table as JSON here")
    args = ap.parse_args(argv)
    dev = jax.devices()[0]
    print(f"per-block analysis, N_Δ = {args.block}, d = 3; device {dev.platform} ({dev.device_kind}), "
          f"{os.cpu_count()} CPU threads, load {os.getloadavg()[0]:.1f}")
    print(f"{'N':>8} {'separate s':>11} {'program s':>10} {'ratio':>6} {'compile sep':>12} {'compile prog':>13}")
    rows = []
    for n in args.particles:
        b = block(n, args.block)
        f_sep, s_sep = timed(lambda b=b: separate(*b), args.repeat)
        f_pro, s_pro = timed(lambda b=b: analyse_block(*b), args.repeat)
        rows.append({"n": n, "block": args.block, "separate_seconds": s_sep, "program_seconds": s_pro,
                     "separate_first_seconds": f_sep, "program_first_seconds": f_pro,
                     "device": dev.platform})
        print(f"{n:8d} {s_sep:11.3f} {s_pro:10.3f} {s_sep / s_pro:6.2f} {f_sep - s_sep:12.2f} {f_pro - s_pro:13.2f}",
              flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
