"""Benchmark of the streaming analysis on a production-sized synthetic run.

The paper's protocol: N = 500 particles, d = 3, 10^5 samples Δ** = √2/(16√π) apart,
VACF blocks of N_Δ = 1024 (Futrelle–McGinty). Velocities are a stationary
Ornstein–Uhlenbeck process (T** = ½, rate γ = 1: D** = T/γ = ½ ℓ²/s*), positions
their time integral, wrapped into a box of side L with image counters: the
SampleBlock contract of docs/architecture.md. Data are made block by block (a run
never holds its trajectory); the generation time is reported apart.

Prints seconds after warm-up (one block computed and discarded first, so jit
compilation is excluded) for: VACF + Green–Kubo over the run, multi-origin FFT MSD,
single-origin MSD, local-flow subtraction (Fourier and cell) with a VACF of the
relative velocities, the shear-mode diagnostic, and the velocity moments; and the
diffusion constants recovered against the exact value.

    JAX_ENABLE_X64=1 python benchmarks/analysis.py [--samples 100000] [--particles 500]

Seconds per block of the run pipeline's analysis (the separate calls against the one
compiled program of analysis.block_program, and the multitau stream), against N:
benchmarks/analysis_scaling.py.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("JAX_ENABLE_X64", "1")
# Run as a script, this file's folder comes first on sys.path and its name would
# shadow the `analysis` package: put the repository root there instead.
_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]
sys.path.insert(0, os.path.dirname(_here))

import jax  # noqa: E402
import numpy as np  # noqa: E402
from scipy.signal import lfilter  # noqa: E402

from analysis.correlation import VACF, block_vacf, vacf_direct  # noqa: E402
from analysis.diffusion import MSD, SingleOriginMSD, green_kubo  # noqa: E402
from analysis.local_flow import (  # noqa: E402
    cell_relative_velocity,
    fourier_relative_velocity,
    shear_mode_energy,
)
from analysis.observables import VelocityMoments  # noqa: E402


class Synthetic:
    """Stationary OU velocities and integrated positions, handed out in blocks."""

    def __init__(self, n, d, dt, temperature, gamma, box, seed=0):
        self.rng = np.random.default_rng(seed)
        self.n, self.d, self.dt, self.box = n, d, dt, box
        self.phi = np.exp(-gamma * dt)
        self.b = np.sqrt(temperature * (1 - self.phi**2))
        self.v = self.rng.normal(scale=np.sqrt(temperature), size=(n, d))
        self.q = self.rng.uniform(0, box, size=(n, d))
        self.i = 0

    def block(self, nb):
        xi = self.rng.standard_normal((nb, self.n, self.d))
        v = lfilter([self.b], [1.0, -self.phi], xi, axis=0, zi=(self.phi * self.v)[None])[0]
        vprev = np.concatenate([self.v[None], v[:-1]])
        q = self.q + np.cumsum(0.5 * self.dt * (v + vprev), axis=0)  # trapezoid integral
        self.v, self.q = v[-1], q[-1]
        image = np.floor(q / self.box).astype(np.int64)
        t = self.dt * (self.i + np.arange(nb))
        self.i += nb
        return t, q - image * self.box, image, v


def _sync(x):
    """Wait for JAX's asynchronous dispatch (accumulators hold device arrays)."""
    rows = getattr(x, "_rows", None)
    jax.block_until_ready(rows if rows is not None else x)


def timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    if isinstance(out, tuple):
        for o in out:
            _sync(o)
    else:
        _sync(out)
    return out, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--particles", type=int, default=500)
    ap.add_argument("--block", type=int, default=1024)
    ap.add_argument("--dimension", type=int, default=3)
    ap.add_argument("--direct", action="store_true", help="also time the O(n²) direct VACF of one block")
    args = ap.parse_args(argv)

    n, d, nb_v = args.particles, args.dimension, args.block
    dt = np.sqrt(2) / (16 * np.sqrt(np.pi))
    T, gamma = 0.5, 1.0
    n_star = 0.5
    box = n_star * (n / n_star) ** (1 / d)
    engine_nb = nb_v  # the engine's block length (any value works: the accumulators buffer)
    print(f"granular analysis benchmark: N={n}, d={d}, {args.samples} samples, N_Δ={nb_v}, "
          f"Δ**={dt:.6f}, L={box:.3f} ℓ; {jax.devices()[0].platform}, "
          f"{os.cpu_count()} CPU threads visible, load average {os.getloadavg()[0]:.1f} "
          f"(timings scale with other load on the machine)")
    print(f"synthetic OU: T**={T}, γ={gamma} → exact D** = T/γ = {T / gamma} ℓ²/s*")

    # warm-up: compile every kernel on one block of the production shape
    src = Synthetic(n, d, dt, T, gamma, box, seed=1)
    t, pos, img, v = src.block(engine_nb)
    q = pos + img * box
    for fn in (lambda: VACF(nb_v, dt).compute(v).pool,
               lambda: MSD(nb_v, dt).compute(q).pool,
               lambda: fourier_relative_velocity(pos, v, box),
               lambda: cell_relative_velocity(pos, v, box),
               lambda: shear_mode_energy(pos[::16], v[::16], box),
               lambda: VelocityMoments().compute(v).a2):
        jax.block_until_ready(fn())
    n_full = args.samples // nb_v
    jax.block_until_ready(green_kubo(np.zeros((n_full, nb_v)) + np.arange(nb_v)[::-1], dt, d))

    src = Synthetic(n, d, dt, T, gamma, box, seed=2)
    acc = {k: 0.0 for k in ("gen", "vacf", "msd", "so", "fourier", "cell", "vacf_rel", "shear", "mom")}
    vacf, vacf_f, vacf_c = VACF(nb_v, dt), VACF(nb_v, dt), VACF(nb_v, dt)
    msd = MSD(nb_v, dt, dimension=d)
    so = SingleOriginMSD(dimension=d)
    mom = VelocityMoments()
    shear = []
    done = 0
    while done < args.samples:
        nb = min(engine_nb, args.samples - done)
        (t, pos, img, v), dtg = timed(src.block, nb)
        acc["gen"] += dtg
        done += nb
        q = pos + img * box
        acc["vacf"] += timed(vacf.compute, v)[1]
        acc["msd"] += timed(msd.compute, q)[1]
        acc["so"] += timed(so.compute, t, q)[1]
        if nb == engine_nb:  # same shapes as the warm-up: no recompilation
            rf, s = timed(fourier_relative_velocity, pos, v, box)
            acc["fourier"] += s
            rc, s = timed(cell_relative_velocity, pos, v, box)
            acc["cell"] += s
            acc["vacf_rel"] += timed(lambda a, b: (vacf_f.compute(a), vacf_c.compute(b)), rf, rc)[1]
            r, s = timed(lambda p, u: shear_mode_energy(p[::16], u[::16], box), pos, v)  # every 16th sample
            acc["shear"] += s
            shear.append(r)
        acc["mom"] += timed(mom.compute, v)[1]
    gk, s_gk = timed(lambda: green_kubo(vacf.pool, dt, d))
    fit_mo, s_fit = timed(lambda: msd.fit(fit_window=(10.0, 25.0)))
    fit_so = so.fit()

    print(f"\nVACF + Green–Kubo of the run: {acc['vacf'] + s_gk:.2f} s "
          f"({vacf.n_blocks} blocks of {nb_v}, {vacf.pending} trailing samples dropped; "
          f"{1e3 * acc['vacf'] / vacf.n_blocks:.1f} ms/block; green_kubo {1e3 * s_gk:.1f} ms)")
    print(f"  pool shape {vacf.pool.shape}; C(0)/3T = {vacf.mean[0] / (3 * T):.4f}")
    print(f"  D_whole     = {float(gk.D_whole):.4f} ± {float(gk.D_whole_error):.4f}  "
          f"(cut at s* = {float(gk.time[int(gk.whole_lag)]):.2f}, C < 2σ)")
    print(f"  D_truncated = {float(gk.D_truncated):.4f} ± {float(gk.D_truncated_error):.4f}  "
          f"(cut at s* = {float(gk.time[int(gk.truncated_lag)]):.2f}, ln C < −4; "
          f"expected T/γ(1−e^(−γs)) = {T / gamma * (1 - np.exp(-gamma * float(gk.time[int(gk.truncated_lag)]))):.4f})")
    print(f"multi-origin MSD (FFT), pool {msd.pool.shape}: {acc['msd'] + s_fit:.2f} s; "
          f"D = {fit_mo.D:.4f} ± {fit_mo.D_error:.4f} (fit s* ∈ {fit_mo.fit_window})")
    print(f"single-origin MSD (paper Eq. 11 fit): {acc['so']:.2f} s; D = {fit_so.D:.4f} ± {fit_so.D_error:.4f}")
    nfb = vacf_f.n_blocks
    print(f"local flow, per block of {engine_nb}×{n}: Fourier {1e3 * acc['fourier'] / nfb:.1f} ms, "
          f"cell (3³) {1e3 * acc['cell'] / nfb:.1f} ms; run totals {acc['fourier']:.2f} s, {acc['cell']:.2f} s; "
          f"two VACFs of relative velocities {acc['vacf_rel']:.2f} s")
    gkf, gkc = green_kubo(vacf_f.pool, dt, d), green_kubo(vacf_c.pool, dt, d)
    print(f"  D_whole of relative velocities: Fourier {float(gkf.D_whole):.4f} ± {float(gkf.D_whole_error):.4f}, "
          f"cell {float(gkc.D_whole):.4f} ± {float(gkc.D_whole_error):.4f}; for independent particles "
          f"the loss lies between 1× and 2× the static one (7/N, ≈27/N), set by how far particles "
          f"move in a correlation time: [{T / gamma * (1 - 14 / n):.4f}, {T / gamma * (1 - 7 / n):.4f}] "
          f"and [{T / gamma * (1 - 54 / n):.4f}, {T / gamma * (1 - 27 / n):.4f}]")
    print(f"shear-mode energy on every 16th sample: {acc['shear']:.2f} s; "
          f"ratio = {np.mean(shear):.3f} (equipartition 1)")
    print(f"velocity moments: {acc['mom']:.2f} s; a2 = {mom.a2:+.4f} ± {mom.a2_error:.4f}, "
          f"T** = {mom.temperature:.4f}")
    print(f"(synthetic data generation, not analysis: {acc['gen']:.2f} s)")

    if args.direct:
        v1 = src.block(nb_v)[3]
        jax.block_until_ready(block_vacf(v1))
        _, s_fft = timed(lambda: block_vacf(v1))
        jax.block_until_ready(vacf_direct(v1[:, :8]))
        out, s_dir = timed(lambda: vacf_direct(v1))
        print(f"one block: FFT {1e3 * s_fft:.1f} ms vs direct O(n²) {1e3 * s_dir:.0f} ms; "
              f"max |Δ| = {float(np.abs(np.asarray(out) - np.asarray(block_vacf(v1))).max()):.2e}")


if __name__ == "__main__":
    main()
