"""Where a run's wall time goes: engine, analysis, storage and start-up, with and without overlap.

``granular run`` is started as a new process (start-up, imports, JIT/XLA
compilation included) for one state point, side by side in each analysis mode
(``GRANULAR_ANALYSIS_THREAD``): ``process`` (a second, single-threaded process),
``1`` (a second thread) and ``0`` (inline), in turn, ``--repeat`` times. From the
finished file (/analysis/engine: engine_seconds, analysis_seconds) and the process
wall time it prints

* wall / engine — the goal is ≤ 1.2 for the paper's protocol;
* the profile: engine, analysis (with a worker it overlaps the engine),
  and the rest (start-up, compilation, storage, the final report; with a worker
  also the waits for it).

The paper's protocol is 1e7 + 1e7 collisions (``--equilibration 10000000
--production 10000000``); the default here is shorter (1e6 + 2e6) to fit a busy
machine; the ratio is what counts.

    python benchmarks/run_overhead.py --n 108 [--equilibration 1000000 --production 2000000] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import h5py

_root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GRANULAR = [sys.executable, "-c", "from granular.cli import command; command()"]


MODES = ("process", "1", "0")


def one(args, path, mode: str) -> dict:
    env = {**os.environ, "PYTHONPATH": _root + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "GRANULAR_ANALYSIS_THREAD": mode}
    cmd = GRANULAR + ["run", "--n", str(args.n), "--density", str(args.density),
                      "--restitution", str(args.restitution), "--equilibration", str(args.equilibration),
                      "--production", str(args.production), "--no-progress", "--force", "--output", path]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if out.returncode:
        raise RuntimeError(out.stderr[-2000:])
    with h5py.File(path, "r") as f:
        e = f["analysis/engine"].attrs
        eng, ana = float(e["engine_seconds"]), float(e["analysis_seconds"])
        blocks = int(e["blocks"])
    return {"mode": mode, "wall_seconds": wall, "engine_seconds": eng, "analysis_seconds": ana,
            "blocks": blocks, "wall_over_engine": wall / eng,
            "other_seconds": wall - eng - (ana if mode == "0" else 0.0)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=108)
    ap.add_argument("--density", type=float, default=0.5)
    ap.add_argument("--restitution", type=float, default=0.9)
    ap.add_argument("--equilibration", type=int, default=1_000_000)
    ap.add_argument("--production", type=int, default=2_000_000)
    ap.add_argument("--repeat", type=int, default=1, help="rounds of the modes, interleaved")
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    work = tempfile.mkdtemp(prefix="granular-overhead-")
    print(f"granular run N={args.n} n*={args.density} α={args.restitution}, "
          f"{args.equilibration:.0e} + {args.production:.0e} collisions; {os.cpu_count()} CPU threads, "
          f"load {os.getloadavg()[0]:.1f}")
    rows = []
    names = {"process": "process", "1": "thread ", "0": "inline "}
    for _ in range(args.repeat):
        for mode in args.modes:
            r = one(args, os.path.join(work, f"run_{mode}.h5"), mode)
            rows.append(r)
            print(f"  analysis {names[mode]}: wall {r['wall_seconds']:6.1f} s, engine "
                  f"{r['engine_seconds']:6.1f} s, analysis {r['analysis_seconds']:5.1f} s ({r['blocks']} blocks), "
                  f"other {r['other_seconds']:5.1f} s; wall/engine = {r['wall_over_engine']:.2f}, "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"args": vars(args), "runs": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
