"""Engine collisions/s against N (10^2 ... 10^6), granular and the anchor, side by side.

    python benchmarks/engine_scaling.py [--anchor PATH] [--sizes 108 500 ...] [--collisions 2e6]

n* = 0.5; ours at alpha = 0.9 with the paper's w*, the anchor (see benchmarks/engine.py)
elastic at the same packing fraction. N = 4k^3 (an FCC start fills every site for both
codes): 108, 500, 4000, 32000, 108000, 1000188. Each point is the best of three stretches
of ``--collisions`` collisions after a melt of 2 and an equilibration of 1 collision per
particle (enough for the rate: it is the cost of an event at that N that is measured).
Writes docs/figures/perf_engine_scaling.json and .png (override with --out STEM).
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from _engine_bench import ROOT, bench  # before granular: it puts the repository root on sys.path

SIZES = [108, 500, 4000, 32000, 108000, 1000188]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--anchor", metavar="PATH", help="anchor binary, called as PATH N PACKFRAC MAXTIME")
    ap.add_argument("--sizes", type=int, nargs="+", default=SIZES)
    ap.add_argument("--collisions", type=float, default=2e6)
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures" / "perf_engine_scaling"),
                    help="output stem: STEM.json and STEM.png")
    ap.add_argument("--merge", metavar="JSON", help="keep the rows of this earlier output for sizes not measured now")
    args = ap.parse_args(argv)
    if args.anchor and not os.access(args.anchor, os.X_OK):
        ap.error(f"--anchor: {args.anchor} is not an executable file")
    core = bench.pin_to_one_core()
    load0 = bench.load_average()
    bench.measure(108, 0.5, 0.9, collisions=2e4, reps=1)  # JIT warm-up / cache load
    rows = []
    for n in args.sizes:
        r = bench.measure(n, 0.5, 0.9, collisions=args.collisions, melt=2.0, equilibration=1.0)
        row = {"n": n, "collisions_per_second": r["collisions_per_second"],
               "events_per_second": r["events_per_second"]}
        if args.anchor:
            a = bench.measure_anchor(args.anchor, n, 0.5, collisions=args.collisions)
            row["anchor_collisions_per_second"] = a["collisions_per_second"]
            row["ratio"] = row["collisions_per_second"] / a["collisions_per_second"]
        rows.append(row)
        print(json.dumps(row), flush=True)
    load1 = bench.load_average()
    if args.merge:
        done = {r["n"] for r in rows}
        rows = sorted([r for r in json.loads(Path(args.merge).read_text())["rows"] if r["n"] not in done] + rows,
                      key=lambda r: r["n"])
    out = {"density": 0.5, "restitution": 0.9, "anchor_restitution": 1.0, "collisions_per_stretch": args.collisions,
           "core": core, "load_average": [load0, load1], "rows": rows}
    Path(args.out + ".json").write_text(json.dumps(out, indent=1) + "\n")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ns = [r["n"] for r in rows]
    ax.plot(ns, [r["collisions_per_second"] for r in rows], "o-", label=r"granular ($\alpha$ = 0.9, HCS)")
    if args.anchor:
        ax.plot(ns, [r["anchor_collisions_per_second"] for r in rows], "s--",
                label=r"Smallenburg's Cell code (elastic)")
    ax.set_xscale("log")
    ax.set_xlabel("N")
    ax.set_ylabel("collisions per second (one core)")
    ax.set_ylim(bottom=0)
    ax.set_title(r"event-driven engine, $n^*$ = 0.5")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out + ".png", dpi=120)
    print(f"wrote {args.out}.json and {args.out}.png; load average {load0} -> {load1}")


if __name__ == "__main__":
    main()
