"""Why the engine's rate falls with N: its work per collision against the cost of a load past the cache.

    python benchmarks/memory_bound.py                        # N = 500 and 32000, n* = 0.5, alpha = 0.9 and 1
    python benchmarks/memory_bound.py --sizes 500 4000 32000 --alpha 0.9 --json FILE

Two measurements, on one core pinned as in engine.py:

* **The latency of a dependent load** against the memory it ranges over: a pointer chase through one
  int64 per 64-byte line, the lines visited in one random cycle, 64 KiB ... 64 MiB (best of three
  chases of 2·10⁶ loads). Where the working set outgrows what a core's caches hold, the step in this
  curve is the price of every access to the state that misses.
* **The engine's work per collision** at each N (prepared as in engine.py: elastic melt, the HCS with
  the Enskog w*, equilibration): collisions/s, and per collision the events popped, cell crossings and
  stale candidates; the neighbours a particle has in its 3^d cells (the pair tests of a full scan, from
  the cell occupancies every quarter of the stretch, also weighted by the particle's own count, as the
  collisions are); and the bytes of the state per particle.

Where the work per collision is the same at two N, the difference of their times per collision is
memory alone; divided by the latency past the cache, it gives the loads per collision whose latency
is not hidden. Printed as a table; ``--json FILE`` writes the rows.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from numba import njit

from _engine_bench import bench  # before granular: it puts the repository root on sys.path

#: Working sets of the pointer chase, in KiB.
CHASE_KIB = (64, 256, 512, 1024, 2048, 4096, 8192, 16384, 65536)
#: Bytes of a cache line (the chase's stride).
LINE_BYTES = 64


@njit(cache=True)
def _chase(successor, steps):
    j = 0
    for _ in range(steps):
        j = successor[j]
    return j


def load_latency(kib: int, steps: int = 2_000_000, seed: int = 1) -> float:
    """Nanoseconds per dependent load over `kib` KiB: one int64 per line, the lines in one random cycle."""
    stride = LINE_BYTES // 8
    lines = kib * 1024 // LINE_BYTES
    order = np.random.default_rng(seed).permutation(lines)
    successor = np.zeros(lines * stride, np.int64)
    successor[order * stride] = np.roll(order, -1) * stride
    _chase(successor, min(steps, 10 * lines))  # the first pass brings in what fits
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        _chase(successor, steps)
        best = min(best, (time.perf_counter() - t) / steps)
    return best * 1e9


def neighbour_counts(st) -> tuple:
    """Mean neighbours of a particle in its 3^d cells (itself excluded), and the mean weighted by that count."""
    d = int(st.dimension[0])
    m = st.wrap.shape[0] - 2
    occupancy = np.bincount(st.cell[:, 0], minlength=m**d).reshape((m,) * d)  # linear cell = x + m (y + m z)
    stencil = np.zeros_like(occupancy)
    for shift in np.ndindex(*(3,) * d):
        stencil += np.roll(occupancy, tuple(s - 1 for s in shift), axis=tuple(range(d)))
    coords = tuple(st.cell[:, 1 + k] for k in reversed(range(d)))
    k = stencil[coords] - 1
    return float(k.mean()), float((k * k).mean() / k.mean())


def work_per_collision(n: int, density: float, alpha: float, collisions: float) -> dict:
    """Rate and work per collision of the engine over `collisions` collisions after its preparation."""
    eng = bench._prepared(n, density, alpha)
    c0 = eng.counters()
    counts = []
    cpu = 0.0
    for _ in range(4):
        t = time.process_time()
        eng.run(int(collisions / 4))
        cpu += time.process_time() - t
        counts.append(neighbour_counts(eng.state))
    c1 = eng.counters()
    done = c1["collisions"] - c0["collisions"]
    per = {k: (c1[k] - c0[k]) / done for k in ("events", "crossings", "invalid")}
    mean, weighted = np.mean(counts, axis=0)
    state_bytes = sum(a.nbytes for a in eng.state)
    return {"n": n, "density": density, "restitution": alpha, "collisions_per_second": done / cpu,
            "ns_per_collision": 1e9 * cpu / done, "events_per_collision": per["events"],
            "crossings_per_collision": per["crossings"], "stale_per_collision": per["invalid"],
            "neighbours": float(mean), "neighbours_weighted": float(weighted),
            "state_bytes_per_particle": state_bytes / n}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 32000])
    ap.add_argument("--alpha", type=float, nargs="+", default=[0.9, 1.0], help="restitution (default 0.9 1)")
    ap.add_argument("--density", type=float, default=0.5, help="n* (default 0.5)")
    ap.add_argument("--collisions", type=float, default=2e6, help="collisions timed at each point (default 2e6)")
    ap.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    args = ap.parse_args(argv)
    if any(n < 2 for n in args.sizes):
        ap.error(f"--sizes: {args.sizes}; each must be at least 2")
    if not all(0.0 < a <= 1.0 for a in args.alpha):
        ap.error(f"--alpha: {args.alpha}; allowed 0 < alpha <= 1")
    core = bench.pin_to_one_core()
    load0 = bench.load_average()
    print(f"pinned to core {core or '-'}; load average {load0}")
    latency = {kib: load_latency(kib) for kib in CHASE_KIB}
    print("dependent load, ns: " + "  ".join(f"{k} KiB {v:.1f}" for k, v in latency.items()), flush=True)
    bench.measure(108, args.density, 0.9, collisions=2e4, reps=1)  # JIT warm-up / cache load
    print(f"{'N':>7} {'alpha':>5} {'k coll/s':>9} {'ns/coll':>8} {'events':>7} {'cross':>6} {'stale':>6} "
          f"{'neigh':>6} {'weighted':>8} {'B/part':>7}")
    rows = []
    for alpha in args.alpha:
        for n in args.sizes:
            r = work_per_collision(n, args.density, alpha, args.collisions)
            rows.append(r)
            print(f"{n:7d} {alpha:5.2f} {r['collisions_per_second'] / 1e3:9.0f} {r['ns_per_collision']:8.0f} "
                  f"{r['events_per_collision']:7.3f} {r['crossings_per_collision']:6.3f} "
                  f"{r['stale_per_collision']:6.3f} {r['neighbours']:6.2f} {r['neighbours_weighted']:8.2f} "
                  f"{r['state_bytes_per_particle']:7.0f}", flush=True)
    far = latency[CHASE_KIB[-1]]
    for alpha in args.alpha:
        by_n = {r["n"]: r for r in rows if r["restitution"] == alpha}
        small, large = min(by_n), max(by_n)
        if small == large:
            continue
        a, b = by_n[small], by_n[large]
        extra = b["ns_per_collision"] - a["ns_per_collision"]
        print(f"alpha = {alpha}: N = {large} / N = {small} rate {a['ns_per_collision'] / b['ns_per_collision']:.2f}; "
              f"work ratio (events {b['events_per_collision'] / a['events_per_collision']:.3f}, neighbours "
              f"{b['neighbours_weighted'] / a['neighbours_weighted']:.3f}); {extra:.0f} ns more per collision = "
              f"{extra / far:.1f} loads at {far:.0f} ns ({CHASE_KIB[-1] // 1024} MiB chase)")
    load1 = bench.load_average()
    print(f"load average after: {load1}")
    if args.json:
        Path(args.json).write_text(json.dumps({"latency_ns": {str(k): v for k, v in latency.items()}, "rows": rows,
                                               "load_average": [load0, load1], "core": core}, indent=1) + "\n")


if __name__ == "__main__":
    main()
