"""The event loop: exact event-driven MD of the steady-state HCS (paper Eqs. 7-9).

Dynamics (Eq. 8): between collisions dq/ds = v, dv/ds = (w/2) v, with s = s* and
v = v**. The factor e^{w(s - s_ref)/2} is common to every particle, so with the
reference velocities u = v e^{-w(s - s_ref)/2} and the clock

    tau(s) = (2/w) (e^{w (s - s_ref)/2} - 1)        (tau = s - s_ref for w = 0)

every particle flies freely, q(tau) = q0 + u (tau - tau0). The collision rule
Eq. (9) is linear in the velocities, so it applies to u unchanged. Collisions are
thus predicted exactly in tau; s and v** follow from the mapping. The resolution
of tau in s is at best eps*(2/w) whatever e^{w s/2}, so the only reason to rebase
(s_ref <- s, u <- v) is to keep u from overflowing: it happens when
e^{w(s-s_ref)/2} reaches REBASE_FACTOR, or s - s_ref reaches REBASE_SPAN.

Pieces (the classic EDMD layout, Rapaport / Smallenburg):
* cell list of m^d cells of side >= sigma, with explicit cell-crossing events;
* lazy updates: particle i is stored at its own clock time;
* one scheduled event per particle, invalidated by the partner's event counter, with
  a horizon (the earliest prediction not kept): a stale candidate with nothing
  predicted before its horizon costs no new scan;
* a calendar queue over particles (Brown, Commun. ACM 31, 1220 (1988)): days of fixed width in tau,
  one doubly linked list per bucket, O(1) to move a particle; it pops the earliest event, the lowest
  slot among equal times (as a tournament tree over the slots would).

Everything lives in plain arrays (``State``); the scalars have names (0-d records
``clock``, ``counter``, ``param``). Every function is ``numba.njit(**JIT)``, but the one
hot loop, ``_run_events`` (``EVENT_LOOP_JIT``, called by ``advance``), into which the helpers
are inlined: it pops an event (queue), executes it (``_execute``: collision, crossing, or a
stale candidate) and hands who must be predicted anew to one rule, ``_update_after_event``.
Lengths are in ell, so sigma = n* (see docs/architecture.md). Per particle, ``body`` holds
one cache line: x y z ux uy uz tau_i s_last (for d = 2 the z components are identically 0,
so one code serves both), and ``event`` another: the particle's scheduled event, collision
candidate, crossing, horizon and collision count (``EVENT_DTYPE``).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

#: Numba options of every kernel function: compiled once into Numba's on-disk cache; the GIL is
#: released (the analysis may run in another thread meanwhile); divisions follow IEEE (no test
#: for zero per division: the prediction keeps inf/nan out of the results by selects).
JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
#: The event loop itself runs without Numba's runtime (NRT): it allocates nothing, and
#: with the runtime every array unpacked from the Cells/Events groups in the inlined
#: helpers cost an atomic reference-count update per event (17 % of the loop's time
#: at N = 500). Rebases and sorts, which allocate, run outside it.
EVENT_LOOP_JIT = {**JIT, "_nrt": False}

INF = np.inf
REBASE_FACTOR = 1.0e4
REBASE_SPAN = 100.0
#: Every SORT_INTERVAL collisions per particle the particles are synchronised and stored
#: in cell order, so that neighbours stay close in memory (large N); exact, like a rebase.
SORT_INTERVAL = 20
#: A pair found closer than sigma*(1 - OVERLAP_TOLERANCE) is an error, not round-off.
OVERLAP_TOLERANCE = 1.0e-9
#: A colliding pair whose normal relative speed is below this fraction of the
#: thermal speed signals inelastic collapse.
COLLAPSE_SPEED = 1.0e-10

# Columns of State.body: one cache line per particle (x y z, u_x u_y u_z, tau_i, s_last)
X, U, T_LOCAL, S_LAST = 0, 3, 6, 7
# Columns of the linked lists (State.cell_link, State.queue_link): the next and the previous node
NEXT, PREV = 0, 1
# Columns of State.cell: the linear cell index, then the cell coordinates along x y z
CELL_INDEX, CELL_COORD = 0, 1

#: State.clock, a 0-d record (float64 fields): the tau clock and the exact time integrals.
CLOCK_DTYPE = np.dtype([
    ("tau_now", np.float64),     # clock reading of the last event
    ("s_ref", np.float64),       # s* at tau = 0 (moves at each rebase)
    ("tau_rebase", np.float64),  # clock reading of the next rebase
    ("kinetic", np.float64),     # sum u^2 (exact bookkeeping through the collisions)
    ("t_integral", np.float64),  # int T** ds* since the production origin, up to tau_acc
    ("tau_acc", np.float64),     # clock reading up to which t_integral is accumulated
    ("virial", np.float64),      # sum sigma |dp**| since the production origin
    ("s_origin", np.float64),    # s* of the production origin
])
#: State.counter, a 0-d record (int64 fields).
COUNTER_DTYPE = np.dtype([
    ("collisions", np.int64),       # all collisions since the start
    ("events", np.int64),           # all events popped from the queue
    ("crossings", np.int64),        # cell crossings
    ("rebases", np.int64),          # rebases (and cell-order sorts)
    ("prod_collisions", np.int64),  # collisions since the production origin
    ("invalid", np.int64),          # stale collision candidates popped
    ("sample_index", np.int64),     # index k of the next sample time s_origin + k Delta**
    ("elastic_tc", np.int64),       # collisions made elastic by the TC model
    ("next_sort", np.int64),        # collision count of the next sort into cell order
    ("fault_first", np.int64),      # slot of the first particle of a failed collision, -1 if none
    ("fault_second", np.int64),     # slot of its partner
])
#: State.param, a 0-d record: the run's parameters as the kernel reads them.
PARAM_DTYPE = np.dtype([
    ("sigma", np.float64),            # diameter, in ell
    ("box", np.float64),              # box length L, in ell
    ("alpha", np.float64),            # restitution coefficient (Eq. 9)
    ("w", np.float64),                # w* of Eq. (8)
    ("tc", np.float64),               # TC-model time, in s* (0: off)
    ("cell_side", np.float64),        # L/m
    ("sample_interval", np.float64),  # Delta**, in s*
    ("cells_per_side", np.int64),     # m
])

#: State.queue, a 0-d record: the calendar queue's scalars (see _queue_update).
QUEUE_DTYPE = np.dtype([
    ("inv_width", np.float64),  # 1 / width of a day, in 1/tau (set at each build)
    ("day", np.int64),          # day of the earliest event: floor(time * inv_width)
    ("first", np.int64),        # slot of the earliest event (the next to execute)
    ("buckets", np.int64),      # number of buckets B, a power of two; day d lives in bucket d mod B
])
#: Day of a time at or beyond FAR_DAY days (an inf time, a crossing far away): all such share one day.
#: (Days are int64; 2**62 leaves room for the + 1 of the walk.)
FAR_DAY = float(1 << 62)
#: A day is this many times the median time to the particles' events over N at the build (about four
#: mean spacings of successive events; the pop scans 1.25 buckets and 3.5 entries on average, and
#: a year of B >= N buckets covers 98-99 % of the scheduled events: benchmarks/queue_replay.py).
DAY_WIDTH_FACTOR = 10.0

#: State.event, one record per particle (64 bytes, one cache line when aligned): everything
#: an event of the particle reads or writes besides its body, so that at large N an event
#: costs one miss for it instead of one per array.
EVENT_DTYPE = np.dtype([
    ("time", np.float64),        # tau of the scheduled event: min(coll_time, cross_time)
    ("coll_time", np.float64),   # tau of the earliest predicted collision
    ("cross_time", np.float64),  # tau of the next cell crossing
    ("horizon", np.float64),     # tau of the earliest collision predicted but not kept (see _scan)
    ("partner", np.int64),       # the collision candidate's partner, -1 if none
    ("stamp", np.int64),         # the partner's collision count when predicted
    ("face", np.int64),          # face of the next crossing, 2*axis + (direction > 0)
    ("count", np.int64),         # collisions of this particle (event validity)
], align=True)
#: The former per-particle event arrays of State, and the EVENT_DTYPE field each became.
EVENT_ARRAYS = {"ev_time": "time", "coll_time": "coll_time", "coll_partner": "partner",
                "coll_stamp": "stamp", "horizon": "horizon", "cross_time": "cross_time",
                "cross_face": "face", "count": "count"}

#: Field names kept under their former index-constant names (read with ``st.counter[K.PROD_COLLISIONS]``).
PROD_COLLISIONS = "prod_collisions"

# Status codes returned by advance(); _run_events also stops with DUE_REBASE / DUE_SORT
OK_SAMPLES, OK_BUDGET, ERR_OVERLAP, ERR_COLLAPSE = 0, 1, -2, -3
DUE_REBASE, DUE_SORT = 2, 3
# Kinds of event popped from the queue
EV_COLLISION, EV_CROSSING, EV_STALE, EV_REBASE = 0, 1, 2, 3


class State(NamedTuple):
    """Full dynamic state of the engine (plain arrays: a checkpoint is these arrays).

    ``clock``, ``counter`` and ``param`` are 0-d records (CLOCK_DTYPE, COUNTER_DTYPE,
    PARAM_DTYPE); the kernel reads them as ``st.clock[()].tau_now``. The per-particle
    event fields live in one record array, ``event``; properties made after the class
    (``_event_field``) give them under their former array names (views, for tests and tools).
    """

    body: np.ndarray         # (N, 8) x y z, u_x u_y u_z, local clock tau_i, s* of last collision
    image: np.ndarray        # (N, 3) int64 periodic image counters
    cell: np.ndarray         # (N, 4) int64: linear cell, then cell coordinates along x y z
    cell_head: np.ndarray    # (ncell,) int64 first particle of a cell, -1 if empty
    cell_link: np.ndarray    # (N, 2) int64 next, previous particle in the same cell
    event: np.ndarray        # (N,) EVENT_DTYPE: scheduled event, candidate, crossing, horizon, count
    queue_link: np.ndarray   # (N+B+1, 2) int64 calendar lists: next, previous node (N slots, B bucket heads, the tail)
    queue_day: np.ndarray    # (N,) int64 day of each particle's event
    queue_time: np.ndarray   # (N,) float64 each particle's event time (the lists' sort key, kept compact)
    queue: np.ndarray        # () QUEUE_DTYPE
    wrap: np.ndarray         # (m+2,) int64 periodic cell coordinate of x+1 for x = -1..m
    wrap_shift: np.ndarray   # (m+2,) float64 the image shift (times L) that goes with it
    face_step: np.ndarray    # (2d,) int64 cell step along the axis of face 2*axis + up: -1 (down), +1 (up)
    clock: np.ndarray        # () CLOCK_DTYPE
    counter: np.ndarray      # () COUNTER_DTYPE
    param: np.ndarray        # () PARAM_DTYPE
    dimension: np.ndarray    # (1,) int64
    ids: np.ndarray          # (N,) int64 particle number stored in each slot (slots are cell-sorted)


def _event_field(name: str) -> property:
    """Read-only view ``st.event[name]`` (Python side only; the kernel reads the records)."""
    return property(lambda st: st.event[name], doc=f'``event["{name}"]``, under its former name (a view).')


# the former per-particle event arrays stay readable under their names (st.coll_partner, ...)
for _old, _name in EVENT_ARRAYS.items():
    setattr(State, _old, _event_field(_name))


_LEGACY = ((CLOCK_DTYPE, "clock"), (COUNTER_DTYPE, "counter"), (PARAM_DTYPE, "param"))


def as_records(st: State) -> State:
    """Return the same state with ``clock``/``counter``/``param`` as 0-d records.

    Accepts records of any shape with one element (as read back from a file) and the
    former flat float/int arrays, whose entries are the fields in order.
    """
    fix = {}
    for dtype, name in _LEGACY:
        a = np.asarray(getattr(st, name))
        rec = np.zeros((), dtype)
        if a.dtype.names is not None:
            if a.size != 1:
                raise ValueError(f"state.{name}: expected one record, got shape {a.shape}")
            a = a.reshape(())
            for f in dtype.names:
                rec[f] = a[f] if f in a.dtype.names else rec[f]
        else:
            if dtype is COUNTER_DTYPE:
                rec["fault_first"] = rec["fault_second"] = -1
            for f, v in zip(dtype.names, a.ravel(), strict=False):
                rec[f] = v
        fix[name] = rec
    return st._replace(**fix)


# ----------------------------------------------------------------------- clock
@njit(**JIT)
def tau_of_s(ds, w):
    """Clock reading for s - s_ref = ds (both in s* units); tau = (2/w)(e^{w ds/2} - 1)."""
    if w == 0.0:
        return ds
    return (2.0 / w) * math.expm1(0.5 * w * ds)


@njit(**JIT)
def s_of_tau(tau, w):
    """Return s - s_ref (s* units) for a clock reading tau; the inverse of :func:`tau_of_s`."""
    if w == 0.0:
        return tau
    return (2.0 / w) * math.log1p(0.5 * w * tau)


@njit(**JIT)
def rebase_time(w):
    """Clock reading at which the next rebase is due."""
    if w == 0.0:
        return REBASE_SPAN
    return tau_of_s(min(2.0 * math.log(REBASE_FACTOR) / w, REBASE_SPAN), w)


# ------------------------------------------------------------- hot-path views
class Cells(NamedTuple):
    """The cell list and its stencil tables (views of State arrays, see State)."""

    cell: np.ndarray
    head: np.ndarray
    link: np.ndarray
    wrap: np.ndarray
    wrap_shift: np.ndarray
    face_step: np.ndarray


class Events(NamedTuple):
    """Each particle's event record (EVENT_DTYPE), and the calendar queue over them."""

    event: np.ndarray
    link: np.ndarray
    day: np.ndarray
    time: np.ndarray
    queue: np.ndarray


# The hot helpers take these groups and unpack them positionally. With Numba's runtime on,
# reading a field of the State by name in the loop cost a reference-count update per read
# (the loop ran at 0.6x) and each unpacked array one per event; the loop now runs without
# the runtime (EVENT_LOOP_JIT), so neither costs anything there.
@njit(inline="always", **JIT)
def _cells(st):
    return Cells(st.cell, st.cell_head, st.cell_link, st.wrap, st.wrap_shift, st.face_step)


@njit(inline="always", **JIT)
def _events(st):
    return Events(st.event, st.queue_link, st.queue_day, st.queue_time, st.queue)


# ----------------------------------------------------------------------- queue
# The calendar: particle i's event at time t belongs to day floor(t * inv_width) (clamped at FAR_DAY),
# kept in the list of bucket day mod B. Nodes 0..N-1 are the particles, N..N+B-1 the bucket heads,
# N+B a tail shared by every list, so that unlinking and linking need no test for an end.
# No event is ever scheduled before the earliest one (every prediction is at or after the clock), so
# the days never fall below the current one, and the earliest event is found in the current day's bucket
# or the next nonempty one.
@njit(inline="always", **JIT)
def _day_of(time, inv_width):
    """Day of an event time: floor(time * inv_width), FAR_DAY at or beyond it (inf and nan included)."""
    x = time * inv_width
    return np.int64(x if x < FAR_DAY else FAR_DAY)


@njit(inline="always", **JIT)
def _queue_update(events, time, i):
    """Particle i's event time changed to `time`: move it to the list of its day (O(1))."""
    _, link, day, qtime, queue = events
    q = queue[()]
    n = qtime.shape[0]
    p = link[i, PREV]
    r = link[i, NEXT]
    link[p, NEXT] = r
    link[r, PREV] = p
    # never before the current day: an event due now stays findable whatever its round-off
    d = max(_day_of(time, q.inv_width), q.day)
    day[i] = d
    qtime[i] = time
    head = n + (d & (q.buckets - 1))
    h = link[head, NEXT]
    link[i, NEXT] = h
    link[i, PREV] = head
    link[h, PREV] = i
    link[head, NEXT] = i


@njit(inline="always", **JIT)
def _queue_settle(events):
    """Find the earliest event (lowest slot among equal times): set queue.first and queue.day.

    Walks the current day's bucket, and the following ones while they hold nothing of their
    day; after a whole year of buckets without one it jumps to the earliest day directly.
    """
    _, link, day, qtime, queue = events
    q = queue[()]
    n = qtime.shape[0]
    mask = q.buckets - 1
    tail = n + q.buckets
    cur = q.day
    empty = 0
    while True:
        j = link[n + (cur & mask), NEXT]
        best = n
        best_time = INF
        while j != tail:
            # selects: whether an entry is of this day or earlier than the best is a coin toss
            tj = qtime[j]
            better = (day[j] == cur) & ((tj < best_time) | ((tj == best_time) & (j < best)))
            best = j if better else best
            best_time = tj if better else best_time
            j = link[j, NEXT]
        if best < n:
            q.first = best
            q.day = cur
            return
        cur += 1
        empty += 1
        if empty > mask:
            cur = day[0]
            for k in range(1, n):
                cur = min(cur, day[k])
            empty = 0


@njit(**JIT)
def _queue_reset(events, inv_width, first_day):
    """Empty every bucket and leave each particle linked to the tail alone (ready for _queue_update)."""
    _, link, _, qtime, queue = events
    q = queue[()]
    n = qtime.shape[0]
    buckets = link.shape[0] - n - 1
    tail = n + buckets
    q.buckets = buckets
    q.inv_width = inv_width
    q.day = first_day
    q.first = 0
    for k in range(n, tail + 1):
        link[k, NEXT] = tail
        link[k, PREV] = k
    for i in range(n):
        link[i, NEXT] = tail
        link[i, PREV] = tail


@njit(**JIT)
def middle_value(a):
    """Return the element of rank ``len(a) // 2`` of ``a`` (the upper median), reordering ``a`` in place.

    Hoare's selection, O(len(a)) on average. The calendar's day width needs only a
    typical time ahead, and this small loop compiles in a fraction of ``np.median``'s time.
    """
    k = a.shape[0] // 2
    lo, hi = 0, a.shape[0] - 1
    while lo < hi:
        pivot = a[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return a[k]


@njit(**JIT)
def _queue_build(events, t):
    """Fill the calendar with every particle's event time (clock at t), choosing the day width."""
    event, _, _, qtime, _ = events
    n = qtime.shape[0]
    ahead = np.empty(n)
    count = 0
    for i in range(n):
        a = event[i].time - t
        if a < INF:
            ahead[count] = a
            count += 1
    spread = middle_value(ahead[:count]) if count > 0 else 0.0
    # any positive width is exact; the median only makes the walk short
    inv_width = n / (DAY_WIDTH_FACTOR * spread) if spread > 0.0 else 1.0
    first_day = _day_of(event[0].time, inv_width)
    for i in range(1, n):
        first_day = min(first_day, _day_of(event[i].time, inv_width))
    _queue_reset(events, inv_width, first_day)
    for i in range(n):
        _queue_update(events, event[i].time, i)
    _queue_settle(events)


@njit(inline="always", **JIT)
def _schedule(i, events):
    """Particle i's event is the earlier of its collision candidate and its crossing."""
    e = events[0][i]
    e.time = min(e.coll_time, e.cross_time)
    _queue_update(events, e.time, i)


# ------------------------------------------------------------------ cell list
@njit(inline="always", **JIT)
def _cell_insert(cell, head, link, i, c):
    cell[i, CELL_INDEX] = c
    h = head[c]
    link[i, NEXT] = h
    link[i, PREV] = -1
    if h >= 0:
        link[h, PREV] = i
    head[c] = i


@njit(inline="always", **JIT)
def _cell_remove(cell, head, link, i):
    p = link[i, PREV]
    q = link[i, NEXT]
    if p >= 0:
        link[p, NEXT] = q
    else:
        head[cell[i, CELL_INDEX]] = q
    if q >= 0:
        link[q, PREV] = p


# ------------------------------------------------------------------ prediction
@njit(inline="always", **JIT)
def _move(body, i, t):
    """Bring particle i to clock time t (lazy update)."""
    dt = t - body[i, T_LOCAL]
    if dt != 0.0:
        body[i, X] += body[i, U] * dt
        body[i, X + 1] += body[i, U + 1] * dt
        body[i, X + 2] += body[i, U + 2] * dt
        body[i, T_LOCAL] = t


@njit(inline="always", **JIT)
def _crossing(i, t, d, body, cells, events, par):
    """Next cell crossing of particle i, at or after clock time t (depends on i alone)."""
    cell = cells[0]
    e = events[0][i]
    a = par.cell_side
    ti = body[i, T_LOCAL]
    best = INF
    face = 0
    for k in range(d):
        # selects, not branches: the sign of v is a coin toss for the predictor
        v = body[i, U + k]
        up = 1 if v > 0.0 else 0
        tc = ti + ((cell[i, 1 + k] + up) * a - body[i, k]) / v
        tc = tc if v != 0.0 else INF
        f = 2 * k + up
        face = f if tc < best else face
        best = min(tc, best)
    e.cross_time = max(best, t)
    e.face = face


@njit(inline="always", **JIT)
def _scan(i, t, d, face, body, cells, events, par):
    """Earliest collision of i after clock time t with the particles of its neighbour cells.

    face < 0: all 3^d neighbour cells; face = 2*axis + up: only the 3^(d-1) cells that
    became adjacent when i entered its cell through that face (one layer further along
    the axis). Improves on the stored candidate (coll_*), which the caller resets for a
    full scan. Every prediction found but not kept lowers i's horizon to its time, so
    that the candidate list stays complete below the horizon: every collision of i
    predicted earlier than horizon[i], with a partner unchanged since it was scanned,
    is the candidate. The contact time solves |r + g dt| = sigma for the earliest root,
    written as c/(sqrt(b^2 - g^2 c) - b) (no cancellation). The z components are 0 for
    d = 2, so one code serves both dimensions.
    """
    cell, head, link, wrap, wsh, face_step = cells
    event = events[0]
    e = event[i]
    sigma2 = par.sigma * par.sigma
    ti = body[i, T_LOCAL]
    dti = t - ti
    u0 = body[i, U]
    u1 = body[i, U + 1]
    u2 = body[i, U + 2]
    x0 = body[i, X] + u0 * dti
    x1 = body[i, X + 1] + u1 * dti
    x2 = body[i, X + 2] + u2 * dti
    # the stencil as loop bounds per axis (the C-style triple loop; no slot tables to chase)
    x_lo, y_lo, z_lo = -1, -1, (-1 if d == 3 else 0)
    x_hi, y_hi, z_hi = 1, 1, -z_lo
    if face >= 0:
        step = face_step[face]
        axis = face >> 1
        if axis == 0:
            x_lo = x_hi = step
        elif axis == 1:
            y_lo = y_hi = step
        else:
            z_lo = z_hi = step
    # wrap tables are indexed by coordinate + 1 (they cover -1..m)
    m = wrap.shape[0] - 2
    cx = cell[i, CELL_COORD] + 1
    cy = cell[i, CELL_COORD + 1] + 1
    cz = cell[i, CELL_COORD + 2] + 1
    best = e.coll_time
    partner = e.partner
    dropped = e.horizon
    for dz in range(z_lo, z_hi + 1):
        az = cz + dz
        plane = m * m * wrap[az]
        h2 = wsh[az] - x2
        for dy in range(y_lo, y_hi + 1):
            ay = cy + dy
            row = plane + m * wrap[ay]
            h1 = wsh[ay] - x1
            for dx in range(x_lo, x_hi + 1):
                ax = cx + dx
                j = head[row + wrap[ax]]
                if j < 0:
                    continue
                h0 = wsh[ax] - x0
                while j >= 0:
                    if j != i:
                        dtj = t - body[j, T_LOCAL]
                        w0 = body[j, U]
                        w1 = body[j, U + 1]
                        w2 = body[j, U + 2]
                        r0 = body[j, X] + w0 * dtj + h0
                        r1 = body[j, X + 1] + w1 * dtj + h1
                        r2 = body[j, X + 2] + w2 * dtj + h2
                        w0 -= u0
                        w1 -= u1
                        w2 -= u2
                        b = r0 * w0 + r1 * w1 + r2 * w2
                        cc = r0 * r0 + r1 * r1 + r2 * r2 - sigma2
                        disc = b * b - (w0 * w0 + w1 * w1 + w2 * w2) * cc
                        # branch-free: the root is computed for every pair, and a pair that does not
                        # meet gets +inf added (a select of constants). Selecting the root itself let
                        # LLVM sink the sqrt and division behind two unpredictable branches. Where
                        # the pair meets (b < 0) the denominator is > 0 and the sum is exact.
                        root = cc / (math.sqrt(max(disc, 0.0)) - b)
                        meets = (b < 0.0) & ((disc > 0.0) | (cc <= 0.0))  # no short circuit: no branch
                        miss = 0.0 if meets else INF
                        tij = (t + max(root, 0.0)) + miss
                        if tij < dropped:
                            if tij < best:
                                dropped = min(dropped, best)  # best is inf, not below, after a stale one is dropped
                                best = tij
                                partner = j
                            else:
                                dropped = tij
                    j = link[j, NEXT]
    e.coll_time = best
    e.partner = partner
    # a face scan starts from a valid candidate (or none): the stamp is the partner's counter now
    e.stamp = event[partner].count if partner >= 0 else 0
    e.horizon = dropped


@njit(inline="always", **JIT)
def _predict(i, t, d, body, cells, events, par):
    """Full prediction for particle i from clock time t: its crossing and every neighbour cell."""
    e = events[0][i]
    _crossing(i, t, d, body, cells, events, par)
    e.coll_time = INF
    e.partner = -1
    e.horizon = INF
    _scan(i, t, d, -1, body, cells, events, par)
    _schedule(i, events)


@njit(inline="always", **JIT)
def _candidate_valid(i, events):
    """Return whether i's collision candidate still holds (it has one; the partner has not collided since)."""
    event = events[0]
    p = event[i].partner
    return p >= 0 and event[i].stamp == event[p].count


@njit(inline="always", **JIT)
def _drop_stale_candidate(i, events):
    """Forget i's candidate if its partner has collided since it was predicted.

    A stale prediction says nothing about the pair any more (the partner's own new
    prediction covers it), so the horizon stays where it is.
    """
    if not _candidate_valid(i, events):
        e = events[0][i]
        e.coll_time = INF
        e.partner = -1


@njit(inline="always", **JIT)
def _candidate_complete(i, events):
    """Return whether i's candidate (valid, or none) is its earliest collision: not past the horizon.

    With no candidate this holds only where no prediction was ever dropped (horizon inf).
    """
    e = events[0][i]
    return e.coll_time <= e.horizon


@njit(inline="always", **JIT)
def _update_after_event(kind, i, partner, face, t, d, body, cells, events, par):
    """Who is predicted anew after an event, and how far (DynamO's fullUpdate, with a horizon).

    * collision of i and partner: both, fully (their old candidates are void);
    * crossing of i: its crossing, and only the cells that just became adjacent through
      `face`, merged into its candidate once a stale one is dropped;
    * stale candidate popped: dropped.

    After a crossing or a stale candidate, i's candidate (or none) is its event if it is
    not past the horizon (_scan); otherwise i is predicted fully. Every other particle
    keeps its event: one whose candidate was i or partner finds it stale (by the
    collision counters) when it comes up.
    """
    if kind == EV_COLLISION:
        _predict(i, t, d, body, cells, events, par)
        _predict(partner, t, d, body, cells, events, par)
        return
    _drop_stale_candidate(i, events)
    if kind == EV_CROSSING:
        _crossing(i, t, d, body, cells, events, par)
        _scan(i, t, d, face, body, cells, events, par)
    if _candidate_complete(i, events):
        _schedule(i, events)
    else:
        _predict(i, t, d, body, cells, events, par)


@njit(**JIT)
def _predict_all(st, t):
    body, cells, events, par, d = st.body, _cells(st), _events(st), st.param[()], st.dimension[0]
    _queue_reset(events, 0.0, 0)  # every prediction lands in bucket 0 (no width yet) until the build spreads them
    for i in range(body.shape[0]):
        _predict(i, t, d, body, cells, events, par)
    _queue_build(events, t)


# ------------------------------------------------------------------- events
@njit(inline="always", **JIT)
def _accumulate_temperature(clock, w, n, d, t):
    """Exact integral of T** ds from the last accumulation to clock time t.

    T(s) = K e^{w(s-s_ref)}/(dN) with K = sum u^2 and ds = dtau/(1 + w tau/2),
    hence int T ds = K/(dN) (tau - tau0)(1 + w (tau + tau0)/4).
    """
    t0 = clock.tau_acc
    clock.t_integral += clock.kinetic / (d * n) * (t - t0) * (1.0 + 0.25 * w * (t + t0))
    clock.tau_acc = t


@njit(inline="always", **JIT)
def _collide(i, j, t, d, body, event, par, clock, counter):
    """Binary inelastic collision, Eq. (9), at clock time t. Returns a status."""
    sigma = par.sigma
    box = par.box
    w = par.w
    n = body.shape[0]
    _move(body, i, t)
    _move(body, j, t)
    r0 = body[j, X] - body[i, X]
    r1 = body[j, X + 1] - body[i, X + 1]
    r2 = body[j, X + 2] - body[i, X + 2]
    # at contact the pair is far closer than L/2: the nearest image
    r0 -= box * round(r0 / box)
    r1 -= box * round(r1 / box)
    if d == 3:
        r2 -= box * round(r2 / box)
    rr = r0 * r0 + r1 * r1 + r2 * r2
    if rr < (sigma * (1.0 - OVERLAP_TOLERANCE)) ** 2:
        counter.fault_first = i
        counter.fault_second = j
        return ERR_OVERLAP
    inv = 1.0 / math.sqrt(rr)
    r0 *= inv
    r1 *= inv
    r2 *= inv
    gn = ((body[i, U] - body[j, U]) * r0 + (body[i, U + 1] - body[j, U + 1]) * r1
          + (body[i, U + 2] - body[j, U + 2]) * r2)
    if gn < COLLAPSE_SPEED * math.sqrt(clock.kinetic / n):
        counter.fault_first = i
        counter.fault_second = j
        return ERR_COLLAPSE

    alpha = par.alpha
    tc = par.tc
    if tc > 0.0:
        s_now = clock.s_ref + s_of_tau(t, w)
        if s_now - body[i, S_LAST] < tc or s_now - body[j, S_LAST] < tc:
            alpha = 1.0
            counter.elastic_tc += 1
        body[i, S_LAST] = s_now
        body[j, S_LAST] = s_now

    _accumulate_temperature(clock, w, n, d, t)
    delta = 0.5 * (1.0 + alpha) * gn
    body[i, U] -= delta * r0
    body[i, U + 1] -= delta * r1
    body[i, U + 2] -= delta * r2
    body[j, U] += delta * r0
    body[j, U + 1] += delta * r1
    body[j, U + 2] += delta * r2
    clock.kinetic -= 0.5 * (1.0 - alpha * alpha) * gn * gn
    # collisional momentum transfer sigma |dp| in ** units (v** = u (1 + w tau/2))
    clock.virial += sigma * delta * (1.0 + 0.5 * w * t)
    event[i].count += 1
    event[j].count += 1
    counter.collisions += 1
    counter.prod_collisions += 1
    return OK_SAMPLES


@njit(inline="always", **JIT)
def _cross(i, code, t, body, image, cells, par, counter):
    """Particle i leaves its cell through face `code` (2*axis + up) at clock time t."""
    cell, head, link, _, _, _ = cells
    a = par.cell_side
    m = par.cells_per_side
    k = code // 2
    _move(body, i, t)
    ck = cell[i, 1 + k]
    _cell_remove(cell, head, link, i)
    if code % 2 == 1:
        nk = ck + 1
        if nk == m:
            nk = 0
            image[i, k] += 1
        body[i, k] = nk * a  # snap onto the face: no drift out of the cell
    else:
        nk = ck - 1
        if nk < 0:
            nk = m - 1
            image[i, k] -= 1
        body[i, k] = (nk + 1) * a
    cell[i, 1 + k] = nk
    stride = 1
    for _ in range(k):
        stride *= m
    _cell_insert(cell, head, link, i, cell[i, CELL_INDEX] + (nk - ck) * stride)
    counter.crossings += 1


@njit(**JIT)
def _sort_by_cell(st):
    """Store the particles in cell order (all synchronised; events are predicted afterwards)."""
    n = st.body.shape[0]
    order = np.argsort(st.cell[:, CELL_INDEX], kind="mergesort")
    body = st.body.copy()
    image = st.image.copy()
    cell = st.cell.copy()
    event = st.event.copy()
    ids = st.ids.copy()
    for new in range(n):
        old = order[new]
        st.body[new] = body[old]
        st.image[new] = image[old]
        st.cell[new] = cell[old]
        st.event[new] = event[old]
        st.ids[new] = ids[old]
    st.cell_head[:] = -1
    for i in range(n - 1, -1, -1):
        _cell_insert(st.cell, st.cell_head, st.cell_link, i, st.cell[i, CELL_INDEX])


@njit(**JIT)
def _rebase(st, t):
    """Synchronise all particles at clock time t and restart the clock there.

    v** at t becomes the new reference velocity u; the round-off drift of the total
    momentum is removed (it would grow like e^{w s/2} relative to the thermal motion);
    every event is predicted anew.
    """
    body = st.body
    clock = st.clock[()]
    counter = st.counter[()]
    n = body.shape[0]
    d = st.dimension[0]
    w = st.param[()].w
    _accumulate_temperature(clock, w, n, d, t)
    scale = 1.0 + 0.5 * w * t
    mean = np.zeros(3)
    for i in range(n):
        _move(body, i, t)
        body[i, T_LOCAL] = 0.0
        for k in range(3):
            body[i, U + k] *= scale
            mean[k] += body[i, U + k]
    kin = 0.0
    for i in range(n):
        for k in range(d):
            body[i, U + k] -= mean[k] / n
            kin += body[i, U + k] ** 2
    clock.kinetic = kin
    clock.s_ref += s_of_tau(t, w)
    clock.tau_now = 0.0
    clock.tau_acc = 0.0
    clock.tau_rebase = rebase_time(w)
    _sort_by_cell(st)
    counter.next_sort = counter.collisions + SORT_INTERVAL * n
    _predict_all(st, 0.0)
    counter.rebases += 1


# ------------------------------------------------------------------ public
@njit(**JIT)
def initialize(st):
    """Fill the cell lists and schedule every particle (clock at 0)."""
    body = st.body
    clock = st.clock[()]
    n = body.shape[0]
    d = st.dimension[0]
    a = st.param[()].cell_side
    m = st.param[()].cells_per_side
    st.cell_head[:] = -1
    kin = 0.0
    for i in range(n):
        c = 0
        mul = 1
        for k in range(d):
            ck = min(max(int(math.floor(body[i, k] / a)), 0), m - 1)
            st.cell[i, 1 + k] = ck
            c += ck * mul
            mul *= m
            kin += body[i, U + k] ** 2
        _cell_insert(st.cell, st.cell_head, st.cell_link, i, c)
    clock.kinetic = kin
    st.counter[()].next_sort = st.counter[()].collisions + SORT_INTERVAL * n
    clock.tau_now = 0.0
    clock.tau_acc = 0.0
    clock.tau_rebase = rebase_time(st.param[()].w)
    _predict_all(st, 0.0)


@njit(**JIT)
def build_queue(st):
    """Build the calendar queue anew from the event records (a state read back without one)."""
    _queue_build(_events(st), st.clock[()].tau_now)


@njit(**JIT)
def set_dynamics(st, alpha, w, tc):
    """Change alpha, w*, t_c: synchronise at the current time with the old w, then switch."""
    _rebase(st, st.clock[()].tau_now)
    par = st.param[()]
    par.alpha = alpha
    par.w = w
    par.tc = tc
    st.clock[()].tau_rebase = rebase_time(w)


@njit(**JIT)
def start_sampling(st, interval):
    """Production starts now: s* origin, sample clock and accumulators reset."""
    clock = st.clock[()]
    counter = st.counter[()]
    clock.tau_acc = clock.tau_now
    clock.s_origin = clock.s_ref + s_of_tau(clock.tau_now, st.param[()].w)
    clock.t_integral = 0.0
    clock.virial = 0.0
    counter.prod_collisions = 0
    counter.sample_index = 0
    st.param[()].sample_interval = interval


@njit(**JIT)
def temperature_integral(st):
    """Return the integral of T** ds* from the production origin to the current time (exact)."""
    clock = st.clock[()]
    n = st.body.shape[0]
    d = st.dimension[0]
    t = clock.tau_now
    t0 = clock.tau_acc
    return clock.t_integral + clock.kinetic / (d * n) * (t - t0) * (1.0 + 0.25 * st.param[()].w * (t + t0))


@njit(inline="always", **JIT)
def _write_sample(st, tau, row, out_pos, out_img, out_vel, out_temp, out_coll):
    body = st.body
    n = body.shape[0]
    d = st.dimension[0]
    scale = 1.0 + 0.5 * st.param[()].w * tau
    v2 = 0.0
    for i in range(n):
        dt = tau - body[i, T_LOCAL]
        p = st.ids[i]
        for k in range(d):
            out_pos[row, p, k] = body[i, k] + body[i, U + k] * dt
            out_img[row, p, k] = st.image[i, k]
            v = body[i, U + k] * scale
            out_vel[row, p, k] = v
            v2 += v * v
    out_temp[row] = v2 / (d * n)
    out_coll[row] = st.counter[()].prod_collisions


@njit(inline="always", **JIT)
def _sample_tau(clock, counter, par):
    """Clock reading of the next sample, s* = s_origin + k Delta** (changes only with k and at rebases)."""
    return tau_of_s(clock.s_origin + counter.sample_index * par.sample_interval - clock.s_ref, par.w)


@njit(**JIT)
def advance(st, max_collisions, n_samples, out_time, out_pos, out_img, out_vel, out_temp, out_coll):
    """Run events until `n_samples` samples are written or `max_collisions` collisions done.

    Samples fall at exact times s_k = s_origin + k*Delta** and only read the state,
    so the trajectory is the same whatever the sampling. Returns (status, samples).
    The events run in :func:`_run_events`; the rebases and sorts it stops for (which
    allocate) run here.
    """
    start = st.counter[()].collisions
    # an int64, not the literal 0: a literal would type (and compile) the event loop twice
    done = np.int64(0)
    while True:
        status, done = _run_events(st, start, max_collisions, n_samples, done, out_time, out_pos, out_img,
                                   out_vel, out_temp, out_coll)
        if status == DUE_REBASE:
            _rebase(st, st.clock[()].tau_rebase)
        elif status == DUE_SORT:
            _rebase(st, st.clock[()].tau_now)
        else:
            return status, done


@njit(**EVENT_LOOP_JIT)
def _run_events(st, start, max_collisions, n_samples, done, out_time, out_pos, out_img, out_vel, out_temp,
                out_coll):
    """Run the event loop until the samples are written, the budget is spent, or a rebase or sort is due.

    Each event: pop the earliest (queue), execute it (collision, crossing, or nothing
    for a stale candidate), then predict anew whoever it concerns (_update_after_event).
    Returns (status, samples written so far), status DUE_REBASE or DUE_SORT included.
    """
    body, image = st.body, st.image
    cells, events = _cells(st), _events(st)
    event, queue = events[0], st.queue[()]
    clock, counter, par = st.clock[()], st.counter[()], st.param[()]
    d = st.dimension[0]
    dt_sample = par.sample_interval
    tau_k = _sample_tau(clock, counter, par)
    while True:
        i = queue.first
        t = event[i].time
        t_rb = clock.tau_rebase
        if n_samples > 0:
            t_lim = min(t, t_rb)
            while done < n_samples and tau_k <= t_lim:
                out_time[done] = counter.sample_index * dt_sample
                _write_sample(st, tau_k, done, out_pos, out_img, out_vel, out_temp, out_coll)
                counter.sample_index += 1
                done += 1
                tau_k = _sample_tau(clock, counter, par)
            if done == n_samples:
                return OK_SAMPLES, done
        if counter.collisions - start >= max_collisions:
            return OK_BUDGET, done
        if t > t_rb:
            return DUE_REBASE, done
        if counter.collisions >= counter.next_sort:
            return DUE_SORT, done
        kind, status = _execute(i, t, d, body, image, cells, events, par, clock, counter)
        if status != OK_SAMPLES:
            return status, done


@njit(inline="always", **JIT)
def _execute(i, t, d, body, image, cells, events, par, clock, counter):
    """Execute particle i's event at clock time t, predict anew whoever it concerns, find the next event.

    Returns (kind, status): EV_CROSSING, EV_COLLISION or EV_STALE (the candidate's partner
    has collided since it was predicted: nothing happens but i's new prediction).
    """
    event = events[0]
    e = event[i]
    clock.tau_now = t
    counter.events += 1
    p = e.partner
    face = e.face
    if e.cross_time <= e.coll_time:
        kind = EV_CROSSING
        _cross(i, face, t, body, image, cells, par, counter)
    elif _candidate_valid(i, events):
        kind = EV_COLLISION
        status = _collide(i, p, t, d, body, event, par, clock, counter)
        if status != OK_SAMPLES:
            return kind, status
    else:
        kind = EV_STALE
        counter.invalid += 1
    _update_after_event(kind, i, p, face, t, d, body, cells, events, par)
    _queue_settle(events)
    return kind, OK_SAMPLES


@njit(**JIT)
def step_event(st):
    """Execute exactly one event (or the rebase due before it), for tests and tools.

    Returns (kind, i, partner, face, t, status): kind is EV_COLLISION, EV_CROSSING, EV_STALE
    or EV_REBASE; i the slot whose event it was, partner its candidate's slot (-1 if none),
    face its next crossing face, t the event's clock reading (tau, before a rebase resets it).
    """
    cells, events = _cells(st), _events(st)
    event = events[0]
    clock, counter, par = st.clock[()], st.counter[()], st.param[()]
    i = st.queue[()].first
    t = event[i].time
    p = event[i].partner
    face = event[i].face
    if t > clock.tau_rebase:
        _rebase(st, clock.tau_rebase)
        return EV_REBASE, i, p, face, t, OK_SAMPLES
    if counter.collisions >= counter.next_sort:
        _rebase(st, clock.tau_now)
        return EV_REBASE, i, p, face, t, OK_SAMPLES
    kind, status = _execute(i, t, st.dimension[0], st.body, st.image, cells, events, par, clock, counter)
    return kind, i, p, face, t, status


@njit(**JIT)
def collide_pair(st, i, j, t):
    """Execute the collision of slots i and j at clock time t (Eq. 9) without any prediction.

    Returns the status of :func:`_collide` (for tests of the collision rule).
    """
    return _collide(i, j, t, st.dimension[0], st.body, st.event, st.param[()], st.clock[()], st.counter[()])
