"""Benchmark of analysis.theory and analysis.memory_kernel (CPU or whatever JAX finds).

1. Theory on a 1000 × 1000 grid of (n*, α) = 10⁶ points, one jit-compiled
   function (χ, a2, ζ*, ω₁**, D_E**, D_Sonine**, η*, L_c, Z), timed after warm-up.
2. 64 memory-kernel fits: one vmapped call vs a Python loop of 64 single fits
   (each after its own warm-up compilation).

Run:  .venv/bin/python benchmarks/analysis_theory.py [--repeats 5]
"""
from __future__ import annotations

import argparse
import math
import os
import pathlib
import statistics
import sys
import time

os.environ.setdefault("JAX_ENABLE_X64", "1")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import numpy as np

from analysis import memory_kernel as mk
from analysis import theory as th


@jax.jit
def theory_grid(density, restitution, temperature):
    """Every theory quantity the report needs, on broadcast (n*, α)."""
    return dict(
        chi=th.contact_value(density, 3),
        a2=th.sonine_a2(restitution, 3),
        zeta=th.enskog_cooling_rate(density, restitution, 3),
        omega1=th.vacf_decay_rate(density, restitution, temperature, 3),
        d_enskog=th.diffusion_enskog(density, restitution, temperature, 3),
        d_sonine=th.diffusion_sonine(density, restitution, temperature, 3),
        eta=th.shear_viscosity(density, restitution, 3),
        critical_length=th.critical_length(density, restitution, 3),
        pressure=th.compressibility_enskog(density, restitution, 3),
    )


def timed(fn, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return statistics.median(times), min(times)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--grid", type=int, default=1000, help="points per axis")
    parser.add_argument("--fits", type=int, default=64)
    args = parser.parse_args(argv)

    print(f"JAX {jax.__version__}, backend {jax.default_backend()}, devices {jax.devices()}")

    # 1. theory grid
    density = jnp.linspace(0.05, 0.9, args.grid)[:, None]
    restitution = jnp.linspace(0.3, 0.999, args.grid)[None, :]
    temperature = 1.0
    start = time.perf_counter()
    jax.block_until_ready(theory_grid(density, restitution, temperature))
    compile_s = time.perf_counter() - start
    median, best = timed(lambda: theory_grid(density, restitution, temperature), args.repeats)
    points = args.grid**2
    print(
        f"theory grid: {points:.0e} (n*, alpha) points, 9 quantities, jit: "
        f"first call {compile_s:.2f} s, then median {median * 1e3:.1f} ms "
        f"(best {best * 1e3:.1f} ms) = {median / points * 1e9:.1f} ns/point"
    )

    # 2. memory-kernel fits on synthetic curves (Δ** sampling, σ = 1e-3)
    delta = math.sqrt(2) / (16 * math.sqrt(math.pi))
    s = delta * np.arange(64)
    rng = np.random.default_rng(0)
    omega = rng.uniform(3.0, 8.0, args.fits)
    l_true = rng.uniform(0.8, 2.5, args.fits)
    m_true = -rng.uniform(0.1, 0.6, args.fits) * l_true
    clean = np.asarray(mk.vacf_model_from_kernel(s[None, :], omega[:, None], m_true[:, None], l_true[:, None]))
    curves = clean + 1e-3 * rng.standard_normal(clean.shape)
    curves[:, 0] = 1.0

    start = time.perf_counter()
    batch = mk.fit_memory_kernel(s, curves, omega, sigma=1e-3)
    jax.block_until_ready(batch)
    batch_compile = time.perf_counter() - start
    batch_median, _ = timed(lambda: mk.fit_memory_kernel(s, curves, omega, sigma=1e-3), args.repeats)

    start = time.perf_counter()
    jax.block_until_ready(mk.fit_memory_kernel(s, curves[0], omega[0], sigma=1e-3))
    single_compile = time.perf_counter() - start

    def loop():
        return [mk.fit_memory_kernel(s, curves[i], omega[i], sigma=1e-3) for i in range(args.fits)]

    loop_median, _ = timed(loop, max(1, args.repeats // 2))
    singles = loop()
    agree = max(
        abs(float(singles[i].integral) - float(batch.integral[i])) / float(batch.integral[i])
        for i in range(args.fits)
    )
    truth = l_true / (omega * (l_true + m_true))
    pull = (np.asarray(batch.integral) - truth) / np.asarray(batch.integral_err)
    print(
        f"memory-kernel fits: {args.fits} curves x {s.size} points; "
        f"vmap: compile {batch_compile:.2f} s, run {batch_median:.3f} s "
        f"({batch_median / args.fits * 1e3:.2f} ms/fit); "
        f"Python loop: compile {single_compile:.2f} s, run {loop_median:.3f} s "
        f"({loop_median / args.fits * 1e3:.2f} ms/fit); speed-up {loop_median / batch_median:.1f}x"
    )
    print(
        f"  batch vs loop max rel. difference of the integral {agree:.1e}; "
        f"converged {int(np.sum(np.asarray(batch.converged)))}/{args.fits}; "
        f"max L-BFGS steps {int(np.max(np.asarray(batch.iterations)))}; "
        f"integral pulls: mean {pull.mean():+.2f}, sd {pull.std():.2f}"
    )


if __name__ == "__main__":
    main()
