"""The event queue alone: the engine's calendar against a tournament tree, on the engine's own operations.

    python benchmarks/queue_replay.py                  # N = 500 and 32000, n* = 0.5, alpha = 0.9
    python benchmarks/queue_replay.py --sizes 108 4000

The engine is prepared as in engine.py (elastic melt, switch to the HCS dynamics with the Enskog w*,
equilibration, 10 collisions per particle each); then, from just after a cell sort, every event is
stepped one by one and what it does to the queue is recorded: the slot popped, and the new event times
of the one or two particles it predicted anew. That sequence is replayed, in one process and alternated, through

* the calendar queue of the kernel (``kernel._queue_update`` and ``kernel._queue_settle``, its day
  width chosen by ``kernel._queue_build`` as in a run), and
* a tournament tree over the slots (the engine's queue until 2026-12-25: winner and time per node,
  a climb that stops at the first node whose result is unchanged).

Both must pop the recorded slot at every step (checked: the replay is exact). Printed: nanoseconds per
event of each (best of three, one core, pinned as in engine.py), their ratio,
and how the calendar's days are filled: buckets and entries its walk visits per pop, and the share of
the scheduled events that lie within one year (B buckets) of the earliest.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np
from numba import njit

from _engine_bench import bench  # before granular: it puts the repository root on sys.path

from granular.engine import kernel as K
from granular.engine.driver import new_queue


def record(n: int, events: int, density: float, alpha: float):
    """Return (t0, popped, partner, time_popped, time_partner) of `events` events (at most one sort
    interval) after a sort."""
    st = bench._prepared(n, density, alpha).state
    while K.step_event(st)[0] != K.EV_REBASE:  # start right after a sort: no rebase in the window
        pass
    events = min(events, K.SORT_INTERVAL * n - 1)  # the window stays within one sort interval
    t0 = st.event["time"].copy()
    popped = np.empty(events, np.int64)
    partner = np.full(events, -1, np.int64)
    t_popped = np.empty(events)
    t_partner = np.zeros(events)
    for m in range(events):
        kind, i, p, _, _, _ = K.step_event(st)
        popped[m], t_popped[m] = i, st.event["time"][i]
        if kind == K.EV_COLLISION:
            partner[m], t_partner[m] = p, st.event["time"][p]
    return t0, popped, partner, t_popped, t_partner


@njit(inline="always")
def _tree_update(tree, tree_time, t, i):
    node = tree.shape[0] // 2 + i
    tree_time[node] = t
    node >>= 1
    while node >= 1:
        a = 2 * node
        b = a + 1
        if tree_time[a] <= tree_time[b]:
            w, tw = tree[a], tree_time[a]
        else:
            w, tw = tree[b], tree_time[b]
        if tree[node] == w and tree_time[node] == tw:
            break
        tree[node] = w
        tree_time[node] = tw
        node >>= 1


@njit
def replay_tree(t0, popped, partner, t_popped, t_partner, repeats):
    """Replay through a tournament tree; returns the number of pops that differ from the record."""
    n = t0.shape[0]
    half = 1
    while half < n:
        half *= 2
    wrong = 0
    tree = np.empty(2 * half, np.int64)
    tree_time = np.empty(2 * half)
    for _ in range(repeats):
        for k in range(half):
            tree[half + k] = k if k < n else -1
            tree_time[half + k] = t0[k] if k < n else np.inf
        for node in range(half - 1, 0, -1):
            a = 2 * node
            b = a + 1
            if tree_time[a] <= tree_time[b]:
                tree[node], tree_time[node] = tree[a], tree_time[a]
            else:
                tree[node], tree_time[node] = tree[b], tree_time[b]
        for m in range(popped.shape[0]):
            i = tree[1]
            wrong += i != popped[m]
            _tree_update(tree, tree_time, t_popped[m], i)
            if partner[m] >= 0:
                _tree_update(tree, tree_time, t_partner[m], partner[m])
    return wrong


@njit
def replay_calendar(events, t0, popped, partner, t_popped, t_partner, repeats):
    """Replay through the kernel's calendar queue; returns the number of pops that differ."""
    event = events[0]
    queue = events[4][()]
    wrong = 0
    for _ in range(repeats):
        for k in range(t0.shape[0]):
            event[k].time = t0[k]
        K._queue_build(events, 0.0)
        for m in range(popped.shape[0]):
            i = queue.first
            wrong += i != popped[m]
            K._queue_update(events, t_popped[m], i)
            if partner[m] >= 0:
                K._queue_update(events, t_partner[m], partner[m])
            K._queue_settle(events)
    return wrong


@njit
def calendar_filling(events, t0, popped, partner, t_popped, t_partner):
    """(buckets, entries) the calendar's walk visits per pop, and the share of events within a year."""
    event, link, day, _, queue_arr = events
    queue = queue_arr[()]
    n = t0.shape[0]
    for k in range(n):
        event[k].time = t0[k]
    K._queue_build(events, 0.0)
    year = queue.buckets / queue.inv_width
    within = 0
    for k in range(n):
        within += t0[k] - t0[queue.first] < year
    buckets = 0
    entries = 0
    for m in range(popped.shape[0]):
        K._queue_update(events, t_popped[m], queue.first)
        if partner[m] >= 0:
            K._queue_update(events, t_partner[m], partner[m])
        cur = queue.day
        K._queue_settle(events)
        for d in range(cur, min(queue.day, cur + queue.buckets) + 1):  # the buckets walked, their entries
            buckets += 1
            j = link[n + (d & (queue.buckets - 1)), 0]
            while j != n + queue.buckets:
                entries += 1
                j = link[j, 0]
    return buckets / popped.shape[0], entries / popped.shape[0], within / n


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 32000], help="particle numbers")
    ap.add_argument("--density", type=float, default=0.5, help="n*")
    ap.add_argument("--alpha", type=float, default=0.9, help="restitution coefficient")
    ap.add_argument("--events", type=float, default=3e5, help="events recorded (at most 20 N)")
    ap.add_argument("--replayed", type=float, default=3e6, help="events replayed per timing")
    args = ap.parse_args(argv)
    bench.pin_to_one_core()
    for n in args.sizes:
        ops = record(n, int(args.events), args.density, args.alpha)
        count = ops[1].shape[0]
        repeats = max(1, int(args.replayed) // count)
        q = new_queue(n)
        events = K.Events(np.zeros(n, K.EVENT_DTYPE), q["queue_link"], q["queue_day"], q["queue_time"], q["queue"])
        best = {"tree": math.inf, "calendar": math.inf}
        for _ in range(3):
            for name in ("tree", "calendar"):
                start = time.perf_counter()
                wrong = replay_tree(*ops, repeats) if name == "tree" else replay_calendar(events, *ops, repeats)
                best[name] = min(best[name], (time.perf_counter() - start) / (repeats * count))
                if wrong:
                    raise SystemExit(f"{name}: {wrong} pops differ from the engine's")
        buckets, entries, within = calendar_filling(events, *ops)
        print(f"N = {n:6d}: {count} events replayed {repeats}x; tree {best['tree'] * 1e9:6.1f} ns/event, "
              f"calendar {best['calendar'] * 1e9:6.1f} ns/event, tree/calendar {best['tree'] / best['calendar']:.2f}; "
              f"per pop {buckets:.2f} buckets, {entries:.2f} entries walked; {within:.1%} of the events within a year",
              flush=True)


if __name__ == "__main__":
    main()
