"""Planar walls: the same Hertz–Mindlin law with ``R* = R_i``, ``m* = m_i`` (docs/design.md section 3).

A wall is an axis-aligned plane named ``xlo``, ``xhi``, ``ylo``, ``yhi``, ``zlo`` or
``zhi`` at the corresponding box face, at rest, with its own material (mixed with the
particle's by the rules of :mod:`.material`).  Its normal points into the box.  Each
particle keeps one tangential history per wall, reset on separation.
"""
from __future__ import annotations

import numpy as np

from ._numba import FASTMATH, njit
from .contact import hertz_mindlin

WALL_NAMES = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")

__all__ = ["WALL_NAMES", "wall_arrays", "wall_forces", "near_walls"]


def wall_arrays(names, box_lo, box_hi):
    """Axis (int64), inward sign (+1 lo, -1 hi) and position (m) of each named wall."""
    axis = np.array([WALL_NAMES.index(n) // 2 for n in names], dtype=np.int64)
    sign = np.array([1.0 if n.endswith("lo") else -1.0 for n in names], dtype=np.float64)
    pos = np.array([box_lo[a] if s > 0 else box_hi[a] for a, s in zip(axis, sign)], dtype=np.float64)
    return axis, sign, pos


@njit(cache=True)
def near_walls(pos, radius, skin, wall_axis, wall_sign, wall_pos):
    """Bit mask (uint8) per particle of the walls closer than ``r + skin`` to its surface.

    Computed at each list build: a particle moves less than ``skin/2`` before the next, so
    the walls not in its mask cannot touch it (and their histories are already reset).
    """
    n = pos.shape[0]
    near = np.zeros(n, np.uint8)
    for i in range(n):
        m = 0
        for w in range(wall_axis.shape[0]):
            if (pos[i, wall_axis[w]] - wall_pos[w]) * wall_sign[w] < radius[i] + skin:
                m |= 1 << w
        near[i] = m
    return near


@njit(cache=True, fastmath=FASTMATH, inline="always")
def wall_forces(i, x, v, omega, r, m, t, wall_axis, wall_sign, wall_pos, wall_hist, near,
                w_ystar, w_gstar, w_damp, w_tratio, w_mu, dt, update):
    """Sum of the wall forces and torques on particle ``i``; updates its wall histories
    when ``update``.  ``near`` is the particle's bit mask of walls within ``r + skin`` at the
    last list build (:func:`near_walls`); other walls cannot be touched before the next.

    Returns ``fx, fy, fz, tx, ty, tz`` (N, N m).
    """
    fx = 0.0; fy = 0.0; fz = 0.0
    tx = 0.0; ty = 0.0; tz = 0.0
    if near == 0:
        return fx, fy, fz, tx, ty, tz
    for w in range(wall_axis.shape[0]):
        if not (near >> w) & 1:
            continue
        a = wall_axis[w]
        s = wall_sign[w]
        h = (x[i, a] - wall_pos[w]) * s          # distance centre -> plane, inward
        if h >= r:
            if update and (wall_hist[i, w, 0] != 0.0 or wall_hist[i, w, 1] != 0.0 or wall_hist[i, w, 2] != 0.0):
                wall_hist[i, w, 0] = 0.0
                wall_hist[i, w, 1] = 0.0
                wall_hist[i, w, 2] = 0.0
            continue
        delta = r - h
        nx = s if a == 0 else 0.0
        ny = s if a == 1 else 0.0
        nz = s if a == 2 else 0.0
        c = r - 0.5 * delta
        fn, ftx, fty, ftz, x0, x1, x2 = hertz_mindlin(
            nx, ny, nz, delta, r, m, w_ystar[t], w_gstar[t], w_damp[t], w_tratio[t], w_mu[t],
            v[i, 0], v[i, 1], v[i, 2], c * omega[i, 0], c * omega[i, 1], c * omega[i, 2],
            wall_hist[i, w, 0], wall_hist[i, w, 1], wall_hist[i, w, 2], dt, update)
        if update:
            wall_hist[i, w, 0] = x0
            wall_hist[i, w, 1] = x1
            wall_hist[i, w, 2] = x2
        fx += fn * nx + ftx
        fy += fn * ny + fty
        fz += fn * nz + ftz
        # torque -c (n x F_t)
        tx -= c * (ny * ftz - nz * fty)
        ty -= c * (nz * ftx - nx * ftz)
        tz -= c * (nx * fty - ny * ftx)
    return fx, fy, fz, tx, ty, tz
