"""Neighbour search: one cell grid per size class + full Verlet lists (docs/design.md section 3).

Size classes ("levels") group particles whose radii lie within a factor 2
(``level = floor(log2(r / r_min))``, empty levels dropped).  Each level has its own cell grid
with cells of at least ``2 r_max(level) + skin``, as LAMMPS ``neigh_modify multi`` and the
MercuryDPM hierarchical grid: a fine never scans gravel-sized cells.  A particle searches its
own level's grid and the grids of *larger* levels only (3 x 3 x 3 cells each).

The Verlet list is a *half* list in CSR form (``offsets``, ``neighbours``): every pair with
``|x_i - x_j| < R_i + R_j + skin`` appears once, in the row of its smaller-level member, or
of the lower index within a level.  A transposed index (``t_offsets``, ``t_entries``: for
each particle, the entries where it is the neighbour, in ascending entry order) lets each
particle gather the forces of its pairs itself: the force kernel computes each pair once
into per-entry storage, then every particle sums its own entries in a fixed order, so the
result is race-free and bit-for-bit the same for any thread count.  Row order is fixed by
the cell traversal (deterministic).  A full build searches each row once, into a buffer of a few
entries per row sized from the old list's mean row length (twice it, plus 4); only a longer row is
searched a second time, straight into the list (the same entries in the same order: about half
the build time of a count pass followed by a write pass).  A search reads its candidates from a
copy of the positions and radii in cell order, a row of cells along x as one or two runs of
consecutive cells, and tests ownership, frozen and moved members only for the pairs within reach;
it is compiled into each loop that calls it (``inline="always"``: a call per particle with two
dozen array arguments had cost as much as the search; together 1.8x faster).  Each entry carries the tangential history of its
contact, seen from the row's particle; on a rebuild it is carried over by matching the
pair's stable ids (negated when the pair changed rows).  Periodic axes use the
minimum-image convention (the box must be longer than twice the largest cutoff).

When only some particles moved since the last build (sleeping and frozen grains do not move),
:func:`update_neighbour_list` gives the same pairs without searching around the others: a pair
of two particles that kept their positions keeps its entry (its distance has not changed), a
moved particle's own row is searched anew, and so are the rows of unmoved particles that own a
pair with a moved one (found from the moved side).  The entries of a row may come in another
order than a full build's (kept entries first), which changes no pair, only the order of a
particle's force sum.
"""
from __future__ import annotations

import math

import numpy as np
from numba import prange

from ._numba import compiled_twice, njit

__all__ = ["assign_levels", "build_grids", "build_neighbour_list", "build_neighbour_list_serial",
           "update_neighbour_list", "update_neighbour_list_serial"]


_NONE = np.zeros(0, np.bool_)        # no "moved" test in _scan
_ALL = np.iinfo(np.int64).max        # no cap on what _scan writes


def assign_levels(radius: np.ndarray, max_levels: int = 12):
    """Size class of each particle and the largest radius of each class.

    Returns ``level`` (int32, N) and ``rmax`` (float64, n_levels).
    """
    if radius.size == 0:
        return np.zeros(0, np.int32), np.zeros(1)
    rmin = radius.min()
    raw = np.minimum(np.floor(np.log2(radius / rmin) + 1e-12).astype(np.int64), max_levels - 1)
    present = np.unique(raw)
    level = np.searchsorted(present, raw).astype(np.int32)
    rmax = np.zeros(present.size)
    np.maximum.at(rmax, level, radius)
    return level, rmax


@njit(cache=True)
def build_grids(pos, radius, level, rmax, skin, box_lo, box_len, periodic):
    """Cell grids of every level; particles binned by a counting sort (index order).

    Returns ``g_lo (L,3)``, ``g_cell (L,3)``, ``g_n (L,3)``, ``g_off (L+1)``,
    ``cell_start (ncells+1)``, ``cell_items (N)``, ``cell_xyzr (N,4)``: the positions and
    radii in cell order (``cell_xyzr[s]`` is particle ``cell_items[s]``), so that a search
    reads the candidates of a run of cells from contiguous memory.
    """
    nlev = rmax.shape[0]
    n = pos.shape[0]
    blo = np.full((nlev, 3), np.inf)
    bhi = np.full((nlev, 3), -np.inf)
    cnt = np.zeros(nlev, np.int64)
    for i in range(n):
        lv = level[i]
        cnt[lv] += 1
        for a in range(3):
            if pos[i, a] < blo[lv, a]:
                blo[lv, a] = pos[i, a]
            if pos[i, a] > bhi[lv, a]:
                bhi[lv, a] = pos[i, a]
    g_lo = np.zeros((nlev, 3))
    g_cell = np.zeros((nlev, 3))
    g_n = np.ones((nlev, 3), np.int64)
    g_off = np.zeros(nlev + 1, np.int64)
    for lv in range(nlev):
        c = 2.0 * rmax[lv] + skin
        limit = max(8 * cnt[lv], 64)
        while True:
            total = 1
            for a in range(3):
                if periodic[a]:
                    na = max(1, int(box_len[a] / c))
                    g_lo[lv, a] = box_lo[a]
                    g_cell[lv, a] = box_len[a] / na
                else:
                    span = bhi[lv, a] - blo[lv, a] if cnt[lv] > 0 else 0.0
                    na = int(span / c) + 1
                    g_lo[lv, a] = blo[lv, a] if cnt[lv] > 0 else 0.0
                    g_cell[lv, a] = c
                g_n[lv, a] = na
                total *= na
            if total <= limit:
                break
            c *= 1.05 * (total / limit) ** (1.0 / 3.0)
        g_off[lv + 1] = g_off[lv] + total
    ncell = g_off[nlev]
    cell_of = np.empty(n, np.int64)
    cell_start = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        lv = level[i]
        idx = 0
        for a in (2, 1, 0):
            k = int(math.floor((pos[i, a] - g_lo[lv, a]) / g_cell[lv, a]))
            k = min(max(k, 0), g_n[lv, a] - 1)
            idx = idx * g_n[lv, a] + k
        cell_of[i] = g_off[lv] + idx
        cell_start[cell_of[i] + 1] += 1
    for c in range(ncell):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    cell_items = np.empty(n, np.int32)
    cell_xyzr = np.empty((n, 4))
    for i in range(n):
        c = cell_of[i]
        s = fill[c]
        cell_items[s] = i
        cell_xyzr[s, 0] = pos[i, 0]; cell_xyzr[s, 1] = pos[i, 1]; cell_xyzr[s, 2] = pos[i, 2]
        cell_xyzr[s, 3] = radius[i]
        fill[c] += 1
    return g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr


@njit(cache=True, inline="always")
def _range(p, cut, lo, cell, n, periodic):
    a = int(math.floor((p - cut - lo) / cell))
    b = int(math.floor((p + cut - lo) / cell))
    if periodic:
        if b - a + 1 > n:
            b = a + n - 1
    else:
        a = max(a, 0)
        b = min(b, n - 1)
    return a, b


@njit(cache=True, inline="always")
def _wrap(c, n):
    """``c % n`` for ``c`` in ``[-n, 2n)`` (a cell index at most one box length outside),
    without an integer division."""
    if c < 0:
        return c + n
    if c >= n:
        return c - n
    return c


@njit(cache=True, inline="always")
def min_image(d, length, periodic):
    """One component of a separation under the minimum-image convention (``periodic``:
    folded into ``[-length/2, length/2]``)."""
    if periodic:
        if d > 0.5 * length:
            return d - length
        if d < -0.5 * length:
            return d + length
    return d


@njit(cache=True, inline="always")
def _x_runs(a, b, n, periodic):
    """The cells ``a..b`` along x as at most two runs of consecutive cell indices, in the order
    ``a, a+1, ..., b`` visits them after wrapping (periodic: ``a >= -n``, ``b < 2n``)."""
    if periodic and a < 0:
        return a + n, n - 1, 0, b
    if periodic and b >= n:
        return a, n - 1, 0, b - n
    return a, b, 0, -1


@njit(cache=True, inline="always")
def _scan(p, lv_first, lv_last, own_level, after, moved, pos, radius, frozen, rmax, skin, box_len,
          periodic, g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr, out, start, cap):
    """The particles ``q`` within ``R_p + R_q + skin`` of ``p`` in levels ``lv_first..lv_last``,
    never two frozen ones; in level ``own_level`` only ``q > p`` (``after``) or ``q < p``;
    never a ``q`` with ``moved[q]`` (an empty ``moved``: no such test).  The first ``cap`` of
    them are written to ``out[start:]`` if ``out`` is non-empty (count mode otherwise).
    Returns the count (all of them, also past ``cap``).

    The candidates of a row of cells along x lie together in ``cell_xyzr`` (one or two runs of
    consecutive cells): the distance test reads them from contiguous memory, and only the
    pairs within reach are tested for ownership, frozen and moved members (about 1.8x faster
    than the tests first, from scattered positions).  The test reads the same bits from either
    member's side (``a - b = -(b - a)``, the minimum image is symmetric, ``R_p + R_q`` commutes),
    so a pair found from ``q`` is found from ``p``."""
    count = 0
    fp = frozen[p]
    write = out.shape[0] > 0
    skip_moved = moved.shape[0] > 0
    xp = pos[p, 0]; yp = pos[p, 1]; zp = pos[p, 2]
    rp = radius[p]
    lx = box_len[0]; ly = box_len[1]; lz = box_len[2]
    px = periodic[0]; py = periodic[1]; pz = periodic[2]
    for lv in range(lv_first, lv_last + 1):
        cut = rp + rmax[lv] + skin
        ax0, ax1 = _range(xp, cut, g_lo[lv, 0], g_cell[lv, 0], g_n[lv, 0], px)
        ay0, ay1 = _range(yp, cut, g_lo[lv, 1], g_cell[lv, 1], g_n[lv, 1], py)
        az0, az1 = _range(zp, cut, g_lo[lv, 2], g_cell[lv, 2], g_n[lv, 2], pz)
        nx = g_n[lv, 0]; ny = g_n[lv, 1]; nz = g_n[lv, 2]
        r0a, r0b, r1a, r1b = _x_runs(ax0, ax1, nx, px)
        mine = lv == own_level
        for cz in range(az0, az1 + 1):
            kz = _wrap(cz, nz) if pz else cz
            for cy in range(ay0, ay1 + 1):
                ky = _wrap(cy, ny) if py else cy
                base = g_off[lv] + (kz * ny + ky) * nx
                for run in range(2):
                    ca, cb = (r0a, r0b) if run == 0 else (r1a, r1b)
                    if ca > cb:             # none (or p lies beside this level's grid)
                        continue
                    for s in range(cell_start[base + ca], cell_start[base + cb + 1]):
                        dx = min_image(xp - cell_xyzr[s, 0], lx, px)
                        dy = min_image(yp - cell_xyzr[s, 1], ly, py)
                        dz = min_image(zp - cell_xyzr[s, 2], lz, pz)
                        rc = rp + cell_xyzr[s, 3] + skin
                        if dx * dx + dy * dy + dz * dz < rc * rc:
                            q = cell_items[s]
                            if mine and ((q <= p) if after else (q >= p)):
                                continue
                            if (fp and frozen[q]) or (skip_moved and moved[q]):
                                continue
                            if write and count < cap:
                                out[start + count] = q
                            count += 1
    return count


@njit(cache=True, inline="always")
def _search(i, nlev, level, pos, radius, frozen, rmax, skin, box_len, periodic,
            g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr, out, start, cap=_ALL):
    """The row of ``i``: its neighbours in its own level after it and in every larger level
    (the first ``cap`` written)."""
    return _scan(i, level[i], nlev - 1, level[i], True, _NONE, pos, radius, frozen, rmax, skin, box_len,
                 periodic, g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr, out, start, cap)


@njit(cache=True, inline="always")
def _search_owners(j, moved, level, pos, radius, frozen, rmax, skin, box_len, periodic,
                   g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr, out, start):
    """The unmoved particles whose row owns a pair with ``j``: in smaller levels, or in its own
    level before it."""
    return _scan(j, 0, level[j], level[j], False, moved, pos, radius, frozen, rmax, skin, box_len,
                 periodic, g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr, out, start, _ALL)


@njit(cache=True)
def _offsets_of(count):
    """CSR offsets (``len(count) + 1``) of rows of ``count`` entries."""
    offsets = np.zeros(count.shape[0] + 1, np.int64)
    for i in range(count.shape[0]):
        offsets[i + 1] = offsets[i] + count[i]
    return offsets


@njit(cache=True)
def _transpose(offsets, nbr):
    """Transposed index of a CSR half list: ``t_offsets``, ``t_entries``, ``t_rows``."""
    n = offsets.shape[0] - 1
    t_offsets = np.zeros(n + 1, np.int64)
    for k in range(offsets[n]):
        t_offsets[nbr[k] + 1] += 1
    for i in range(n):
        t_offsets[i + 1] += t_offsets[i]
    fill = t_offsets[:-1].copy()
    t_entries = np.empty(offsets[n], np.int64)
    t_rows = np.empty(offsets[n], np.int32)
    for i in range(n):
        for k in range(offsets[i], offsets[i + 1]):
            j = nbr[k]
            t_entries[fill[j]] = k
            t_rows[fill[j]] = i
            fill[j] += 1
    return t_offsets, t_entries, t_rows


@njit(cache=True, inline="always")
def _carry(k, i, j, ids, old_index, old_offsets, old_nbr, old_ids, old_hist, hist):
    """History of new entry ``k`` (pair ``i``-``j``) from the old list, matched by ids (negated
    when the pair was in ``j``'s row)."""
    oi = old_index[i]
    oj = old_index[j]
    if oi < 0 or oj < 0:
        return
    idj = ids[j]
    for k2 in range(old_offsets[oi], old_offsets[oi + 1]):
        if old_ids[old_nbr[k2]] == idj:
            hist[k, 0] = old_hist[k2, 0]
            hist[k, 1] = old_hist[k2, 1]
            hist[k, 2] = old_hist[k2, 2]
            return
    idi = ids[i]
    for k2 in range(old_offsets[oj], old_offsets[oj + 1]):
        if old_ids[old_nbr[k2]] == idi:
            hist[k, 0] = -old_hist[k2, 0]
            hist[k, 1] = -old_hist[k2, 1]
            hist[k, 2] = -old_hist[k2, 2]
            return


def _build_neighbour_list_py(pos, radius, frozen, level, rmax, skin, box_lo, box_len, periodic,
                             ids, old_index, old_offsets, old_nbr, old_ids, old_hist):
    """Half Verlet list (CSR) with its transposed index; histories carried over by ids.

    Parameters
    ----------
    pos : (N, 3) float64
        Positions, wrapped into the box along periodic axes.
    radius : (N,) float64
    frozen : (N,) bool
        Pairs of two frozen particles are left out (they never interact).
    level : (N,) int32
        Size class of each particle (:func:`assign_levels`); ``rmax`` its largest radius.
    skin : float, m
    box_lo, box_len : (3,) float64; periodic : (3,) bool
    ids : (N,) int64
        Stable particle ids.
    old_index : (N,) int64
        Row of each particle in the old list (-1: new particle).
    old_offsets, old_nbr, old_ids, old_hist
        Old list: CSR offsets, neighbour rows, the ids of the old rows, history (E_old, 3).

    Returns
    -------
    offsets : (N+1,) int64; neighbours : (E,) int32; hist : (E, 3) float64;
    t_offsets : (N+1,) int64; t_entries : (E,) int64; t_rows : (E,) int32 (the row owning
    each transposed entry)
    """
    n = pos.shape[0]
    nlev = rmax.shape[0]
    g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr = build_grids(
        pos, radius, level, rmax, skin, box_lo, box_len, periodic)
    # one search per row into a buffer of ``cap`` entries per row (from the old list's mean row
    # length); only a row longer than that is searched a second time, straight into the list
    old_rows = old_offsets.shape[0] - 1
    mean_row = old_offsets[old_rows] / old_rows if old_rows > 0 else 4.0
    cap = min(int(2.0 * mean_row) + 4, 64)
    buf = np.empty(n * cap, np.int32)
    count = np.zeros(n, np.int64)
    for i in prange(n):
        count[i] = _search(i, nlev, level, pos, radius, frozen, rmax, skin, box_len, periodic,
                           g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr, buf, i * cap, cap)
    offsets = _offsets_of(count)
    nbr = np.empty(offsets[n], np.int32)
    for i in prange(n):
        c = count[i]
        if c > cap:
            _search(i, nlev, level, pos, radius, frozen, rmax, skin, box_len, periodic,
                    g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr, nbr, offsets[i])
        else:
            o = offsets[i]
            b = i * cap
            for k in range(c):
                nbr[o + k] = buf[b + k]
    # transposed index: for each j, the entries (i, j) in ascending entry order
    t_offsets, t_entries, t_rows = _transpose(offsets, nbr)
    # carry the tangential history over by stable ids
    hist = np.zeros((offsets[n], 3))
    for i in prange(n):
        for k in range(offsets[i], offsets[i + 1]):
            _carry(k, i, nbr[k], ids, old_index, old_offsets, old_nbr, old_ids, old_hist, hist)
    return offsets, nbr, hist, t_offsets, t_entries, t_rows


build_neighbour_list, build_neighbour_list_serial = compiled_twice(
    _build_neighbour_list_py, "build_neighbour_list_serial")


def _update_neighbour_list_py(pos, radius, frozen, level, rmax, skin, box_lo, box_len, periodic,
                              ids, moved, offsets, nbr, hist):
    """The list of :func:`build_neighbour_list` when only the particles with ``moved`` set
    changed position since ``offsets, nbr, hist`` were built (same particles in the same rows,
    same radii, frozen flags and skin).

    Kept: the old entries of two unmoved particles, with their histories.  Searched: the row
    of every moved particle (:func:`_search`) and, from each moved particle, the unmoved
    owners of its other pairs (:func:`_search_owners`); their histories are carried over by
    ids as in a full build.  Row ``i`` holds its kept entries first (old order), then its
    pairs with moved particles in ascending order of them; a moved row is in search order.
    Returns what :func:`build_neighbour_list` returns.
    """
    n = pos.shape[0]
    nlev = rmax.shape[0]
    g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr = build_grids(
        pos, radius, level, rmax, skin, box_lo, box_len, periodic)
    empty = np.zeros(0, np.int32)
    moved_idx = np.flatnonzero(moved)
    nm = moved_idx.shape[0]
    # the unmoved owners of the pairs of each moved particle (CSR over moved_idx)
    o_count = np.zeros(nm, np.int64)
    for a in prange(nm):
        o_count[a] = _search_owners(moved_idx[a], moved, level, pos, radius, frozen, rmax, skin, box_len,
                                    periodic, g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr, empty, 0)
    o_off = _offsets_of(o_count)
    owners = np.empty(o_off[nm], np.int32)
    for a in prange(nm):
        if o_count[a] > 0:
            _search_owners(moved_idx[a], moved, level, pos, radius, frozen, rmax, skin, box_len, periodic,
                           g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr, owners, o_off[a])
    # row lengths: moved rows searched, unmoved rows = kept + pairs with moved particles
    count = np.zeros(n, np.int64)
    for i in prange(n):
        if moved[i]:
            count[i] = _search(i, nlev, level, pos, radius, frozen, rmax, skin, box_len, periodic,
                               g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr, empty, 0)
        else:
            c = 0
            for k in range(offsets[i], offsets[i + 1]):
                if not moved[nbr[k]]:
                    c += 1
            count[i] = c
    kept = count.copy()
    for q in range(o_off[nm]):
        count[owners[q]] += 1
    new_off = _offsets_of(count)
    new_nbr = np.empty(new_off[n], np.int32)
    new_hist = np.zeros((new_off[n], 3))
    fresh = np.zeros(new_off[n], np.uint8)          # entries whose history is carried by ids
    for i in prange(n):
        k = new_off[i]
        if moved[i]:
            if count[i] > 0:
                _search(i, nlev, level, pos, radius, frozen, rmax, skin, box_len, periodic,
                        g_lo, g_cell, g_n, g_off, cell_start, cell_items, cell_xyzr, new_nbr, k)
            for q in range(k, new_off[i + 1]):
                fresh[q] = 1
        else:
            for k2 in range(offsets[i], offsets[i + 1]):
                j = nbr[k2]
                if not moved[j]:
                    new_nbr[k] = j
                    new_hist[k, 0] = hist[k2, 0]
                    new_hist[k, 1] = hist[k2, 1]
                    new_hist[k, 2] = hist[k2, 2]
                    k += 1
    fill = new_off[:-1] + kept                      # unmoved rows: pairs with moved particles next
    for a in range(nm):                             # ascending moved particle: a fixed order
        j = moved_idx[a]
        for q in range(o_off[a], o_off[a + 1]):
            i = owners[q]
            new_nbr[fill[i]] = j
            fresh[fill[i]] = 1
            fill[i] += 1
    identity = np.arange(n)
    for i in prange(n):
        for k in range(new_off[i], new_off[i + 1]):
            if fresh[k]:
                _carry(k, i, new_nbr[k], ids, identity, offsets, nbr, ids, hist, new_hist)
    t_offsets, t_entries, t_rows = _transpose(new_off, new_nbr)
    return new_off, new_nbr, new_hist, t_offsets, t_entries, t_rows


update_neighbour_list, update_neighbour_list_serial = compiled_twice(
    _update_neighbour_list_py, "update_neighbour_list_serial")
