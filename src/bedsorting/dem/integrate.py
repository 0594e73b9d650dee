"""Velocity-Verlet time integration of translation and rotation (LAMMPS ``fix nve/sphere``).

One step of length ``dt`` (``dtf = dt/2``)::

    v += dtf F/m;   x += dt v;   omega += dtf T/I          (initial_integrate)
    [neighbour check; forces F, T at the new positions and half-step velocities]
    v += dtf F/m;   omega += dtf T/I                         (final_integrate)

with ``I = 2/5 m r^2``.  Frozen and sleeping particles (:mod:`.sleeping`) are skipped (not
moved) but stay in every contact with a moving particle.  :func:`run_steps` runs many steps inside one compiled loop and
returns to Python only when the Verlet list needs a rebuild (a particle moved more than
half the skin since the last build) or the steps are done.

Forces take two passes over the half Verlet list (:mod:`.neighbour`): the *pair* pass
computes each pair's force once (a ``prange`` over rows; an entry and its history belong to
one row) into per-entry storage; the *gather* pass lets each particle sum its own entries,
then the entries where it is the neighbour, in ascending order, then walls, gravity,
buoyancy and drag, and apply the final half kick.  No two threads write the same memory and
every sum has a fixed order, so results are race-free and bit-for-bit identical for any
thread count.
"""
from __future__ import annotations

import math

import numpy as np
from numba import prange

from ._numba import FASTMATH, compiled_twice, njit
from .contact import hertz_mindlin
from .fluid import drag_force, drag_torque
from .neighbour import min_image
from .walls import wall_forces

__all__ = ["run_steps", "run_steps_serial", "compute_forces", "compute_forces_serial",
           "STATUS_DONE", "STATUS_REBUILD", "PAIR_COLUMNS"]

STATUS_DONE = 0
STATUS_REBUILD = 1

#: Columns of the per-entry record the pair pass writes and the gather reads: ``delta/2`` (-1:
#: not touching), the pair's force on the row's particle, ``n x F_t``, and one spare, so that an
#: entry is one 64-byte record (the gather reads the entries where a particle is the neighbour
#: in scattered order: one cache line each, where three separate arrays cost three).
PAIR_COLUMNS = 8


@njit(cache=True, fastmath=FASTMATH, inline="always")
def _pair_row(i, pos, vel, omega, radius, mass, inv_mass, mtype, frozen, asleep, offsets, nbr, hist,
              pair, row_sum, p_ystar, p_gstar, p_damp, p_tratio, p_mu, box_len,
              periodic, dt, update):
    """Per entry ``k`` of row ``i``, into ``pair[k]``: ``delta/2`` (-1 when not touching), the
    pair's force on ``i`` and ``n x F_t`` (one record per entry, :data:`PAIR_COLUMNS`).  Advances and
    resets the histories when ``update``.  Pairs of two resting particles (frozen or
    asleep) are skipped, their histories kept.

    Writes the force and torque on ``i`` of its own row's pairs into ``row_sum[i]``
    (``fx, fy, fz, tx, ty, tz``), summed in entry order: the first part of :func:`_gather`'s sum, taken while the pair's
    values are in registers (the gather then reads only the entries where ``i`` is the
    neighbour; the same additions in the same order, so bit-identical to summing them
    there)."""
    lx = box_len[0]; ly = box_len[1]
    px = periodic[0]; py = periodic[1]
    xi = pos[i, 0]; yi = pos[i, 1]; zi = pos[i, 2]
    ri = radius[i]; imi = inv_mass[i]; ti = mtype[i]; fi = frozen[i] or asleep[i] != 0
    vxi = vel[i, 0]; vyi = vel[i, 1]; vzi = vel[i, 2]
    wxi = omega[i, 0]; wyi = omega[i, 1]; wzi = omega[i, 2]
    sfx = 0.0; sfy = 0.0; sfz = 0.0
    stx = 0.0; sty = 0.0; stz = 0.0
    for k in range(offsets[i], offsets[i + 1]):
        j = nbr[k]
        if fi and (frozen[j] or asleep[j] != 0):
            continue        # read by no gather: both members rest
        pair[k, 0] = -1.0
        dx = min_image(xi - pos[j, 0], lx, px)
        dy = min_image(yi - pos[j, 1], ly, py)
        dz = zi - pos[j, 2]
        rj = radius[j]
        rsum = ri + rj
        r2 = dx * dx + dy * dy + dz * dz
        if r2 >= rsum * rsum:
            if update and (hist[k, 0] != 0.0 or hist[k, 1] != 0.0 or hist[k, 2] != 0.0):
                hist[k, 0] = 0.0
                hist[k, 1] = 0.0
                hist[k, 2] = 0.0
            continue
        r = math.sqrt(r2)
        rinv = 1.0 / r
        nx = dx * rinv; ny = dy * rinv; nz = dz * rinv
        delta = rsum - r
        tj = mtype[j]
        inv_msum = imi + inv_mass[j]
        q = 1.0 / (rsum * inv_msum)        # R* = R_i R_j/(R_i+R_j), m* = 1/(1/m_i+1/m_j)
        hd = 0.5 * delta
        ci = ri - hd
        cj = rj - hd
        fn, ftx, fty, ftz, x0, x1, x2 = hertz_mindlin(
            nx, ny, nz, delta, ri * rj * inv_msum * q, rsum * q,
            p_ystar[ti, tj], p_gstar[ti, tj], p_damp[ti, tj], p_tratio[ti, tj], p_mu[ti, tj],
            vxi - vel[j, 0], vyi - vel[j, 1], vzi - vel[j, 2],
            ci * wxi + cj * omega[j, 0], ci * wyi + cj * omega[j, 1], ci * wzi + cj * omega[j, 2],
            hist[k, 0], hist[k, 1], hist[k, 2], dt, update)
        if update:
            hist[k, 0] = x0
            hist[k, 1] = x1
            hist[k, 2] = x2
        pfx = fn * nx + ftx
        pfy = fn * ny + fty
        pfz = fn * nz + ftz
        qx = ny * ftz - nz * fty
        qy = nz * ftx - nx * ftz
        qz = nx * fty - ny * ftx
        pair[k, 0] = hd
        pair[k, 1] = pfx; pair[k, 2] = pfy; pair[k, 3] = pfz
        pair[k, 4] = qx; pair[k, 5] = qy; pair[k, 6] = qz
        sfx += pfx; sfy += pfy; sfz += pfz
        stx -= ci * qx; sty -= ci * qy; stz -= ci * qz
    row_sum[i, 0] = sfx; row_sum[i, 1] = sfy; row_sum[i, 2] = sfz
    row_sum[i, 3] = stx; row_sum[i, 4] = sty; row_sum[i, 5] = stz


@njit(cache=True, fastmath=FASTMATH, inline="always")
def _gather(i, row_sum, pos, vel, omega, radius, mass, mtype, t_offsets, t_entries,
            pair, wall_axis, wall_sign, wall_pos, wall_hist, wall_near,
            w_ystar, w_gstar, w_damp, w_tratio, w_mu, body_mass, gravity, fluid_density,
            fluid_viscosity, torque_viscosity, dt, update):
    """Total force and torque on ``i``: own entries (summed by :func:`_pair_row` into
    ``row_sum[i]``), then transposed entries, then walls, gravity with buoyancy, drag, and the
    fluid's torque on its spin (``torque_viscosity`` the fluid's viscosity, or 0 without it).
    Torque of a pair on either member: ``-c (n x F_t)`` with its own contact radius
    ``c = R - delta/2``."""
    ri = radius[i]
    fx = row_sum[i, 0]; fy = row_sum[i, 1]; fz = row_sum[i, 2]
    tx = row_sum[i, 3]; ty = row_sum[i, 4]; tz = row_sum[i, 5]
    for q in range(t_offsets[i], t_offsets[i + 1]):
        k = t_entries[q]
        hd = pair[k, 0]
        if hd < 0.0:
            continue
        c = ri - hd
        fx -= pair[k, 1]; fy -= pair[k, 2]; fz -= pair[k, 3]
        tx -= c * pair[k, 4]; ty -= c * pair[k, 5]; tz -= c * pair[k, 6]
    wfx, wfy, wfz, wtx, wty, wtz = wall_forces(
        i, pos, vel, omega, ri, mass[i], mtype[i], wall_axis, wall_sign, wall_pos,
        wall_hist, wall_near[i], w_ystar, w_gstar, w_damp, w_tratio, w_mu, dt, update)
    fx += wfx + body_mass[i] * gravity[0]
    fy += wfy + body_mass[i] * gravity[1]
    fz += wfz + body_mass[i] * gravity[2]
    if fluid_viscosity > 0.0:
        dfx, dfy, dfz = drag_force(vel[i, 0], vel[i, 1], vel[i, 2], 2.0 * ri,
                                   fluid_density, fluid_viscosity)
        fx += dfx; fy += dfy; fz += dfz
    if torque_viscosity > 0.0:
        dtx, dty, dtz = drag_torque(omega[i, 0], omega[i, 1], omega[i, 2], 2.0 * ri, fluid_density,
                                    torque_viscosity)
        tx += dtx; ty += dty; tz += dtz
    return fx, fy, fz, tx + wtx, ty + wty, tz + wtz


@njit(cache=True, fastmath=FASTMATH, inline="always")
def _speed2(i, vel, omega, radius):
    """The larger of the squared speed and the squared surface speed of the spin of ``i``."""
    v2 = vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2]
    w2 = (omega[i, 0] * omega[i, 0] + omega[i, 1] * omega[i, 1] + omega[i, 2] * omega[i, 2]) * (
        radius[i] * radius[i])
    return max(v2, w2)


@njit(cache=True, fastmath=FASTMATH, inline="always")
def _woken(i, moving, offsets, nbr, t_offsets, t_entries, t_rows, pair):
    """A sleeping ``i`` touching a moving particle (``delta/2`` of a pair with an awake member
    is this step's)."""
    w = False
    for k in range(offsets[i], offsets[i + 1]):   # no early exit: a branch-free loop is faster
        w |= (moving[nbr[k]] != 0) & (pair[k, 0] >= 0.0)
    for q in range(t_offsets[i], t_offsets[i + 1]):
        w |= (moving[t_rows[q]] != 0) & (pair[t_entries[q], 0] >= 0.0)
    return w


@njit(cache=True)
def _apply_and_list(frozen, asleep, calm, moving, sleep_flag, vel, omega, force, torque,
                    offsets, nbr, t_offsets, t_rows, mark, awake_idx, rows_idx, edge_idx, counts):
    """Apply the pending sleep changes, then list, in ascending order, the awake particles
    (``awake_idx``), the rows with an awake member in some entry (``rows_idx``: the pair
    pass) and the sleepers with an awake Verlet neighbour (``edge_idx``: the candidates of
    the wake test).
    ``counts`` receives the three lengths.  Serial, O(N + entries of awake particles)."""
    n = frozen.shape[0]
    for i in range(n):
        flag = sleep_flag[i]
        if flag != 0:
            sleep_flag[i] = 0
            if flag == 1:
                asleep[i] = 0
                calm[i] = 0
            else:
                asleep[i] = 1
                moving[i] = 0
                for a in range(3):
                    vel[i, a] = 0.0; omega[i, a] = 0.0
                    force[i, a] = 0.0; torque[i, a] = 0.0
        mark[i] = 0
    n_asleep = 0
    for i in range(n):
        n_asleep += asleep[i]
    if n_asleep == 0:          # nobody asleep: every row, no wake candidates (no entry scan)
        na = 0
        for i in range(n):
            rows_idx[i] = i
            if not frozen[i]:
                awake_idx[na] = i
                na += 1
        counts[0] = na
        counts[1] = n
        counts[2] = 0
        return
    na = 0
    for i in range(n):
        if frozen[i] or asleep[i] != 0:
            continue
        awake_idx[na] = i
        na += 1
        mark[i] |= 1                                   # its own row
        for k in range(offsets[i], offsets[i + 1]):
            j = nbr[k]
            if asleep[j] != 0:
                mark[j] |= 2                           # a sleeper beside an awake grain
        for q in range(t_offsets[i], t_offsets[i + 1]):
            j = t_rows[q]
            mark[j] |= 1                               # a row with an entry of i
            if asleep[j] != 0:
                mark[j] |= 2
    nr = 0
    ne = 0
    for i in range(n):
        if mark[i] & 1:
            rows_idx[nr] = i
            nr += 1
        if mark[i] & 2:
            edge_idx[ne] = i
            ne += 1
    counts[0] = na
    counts[1] = nr
    counts[2] = ne


def _run_steps_py(nsteps, start_at_force, dt, pos, vel, omega, force, torque, xref,
                  radius, mass, inv_mass, inv_inertia, body_mass, mtype, frozen,
                  asleep, calm, sleep_v2, wake_v2, sleep_steps,
                  offsets, nbr, hist, t_offsets, t_entries, t_rows, pair,
                  p_ystar, p_gstar, p_damp, p_tratio, p_mu,
                  wall_axis, wall_sign, wall_pos, wall_hist, wall_near,
                  w_ystar, w_gstar, w_damp, w_tratio, w_mu,
                  gravity, fluid_density, fluid_viscosity, torque_viscosity, box_len, periodic, half_skin,
                  chunk_disp, chunk_step):
    """Advance up to ``nsteps`` velocity-Verlet steps.

    Returns ``(steps_done, status, max_step)``: ``status`` is :data:`STATUS_DONE` or
    :data:`STATUS_REBUILD` (returned after the drift of step ``steps_done``; rebuild the
    list and call again with ``start_at_force=True``); ``max_step`` is the largest
    displacement of a particle in one step (m).  Compiled twice: :func:`run_steps`
    (threaded) and :func:`run_steps_serial` (one thread, for small systems).

    The passes run over compact lists (awake particles, rows of the pair pass, wake
    candidates; :func:`_apply_and_list`), so resting particles cost nothing.  Sleeping
    (:mod:`.sleeping`, on when ``sleep_steps > 0``): at its final kick an awake particle
    counts its quiet steps (``calm``: below the quiet speed, ``sleep_v2`` squared) and marks
    whether it moves fast enough to wake a grain it touches (``wake_v2``); then a sleeper
    touching such a particle is flagged to wake.  The changes of a step are applied after
    it, when the lists are rebuilt; every decision reads one step's state, and no pass
    depends on the order of its particles, so results do not depend on the thread count.  A
    particle falling asleep has its velocity, spin, force and torque set to zero; a waking
    one starts from rest.
    """
    n = pos.shape[0]
    dtf = 0.5 * dt
    nchunk = chunk_disp.shape[0]
    max_step2 = 0.0
    lim2 = half_skin * half_skin
    moving = np.zeros(n, np.uint8)         # this step's: set at the kick of every awake grain
    sleep_flag = np.zeros(n, np.uint8)     # changes decided in a step, applied after it
    mark = np.empty(n, np.uint8)
    awake_idx = np.empty(n, np.int32)
    rows_idx = np.empty(n, np.int32)
    edge_idx = np.empty(n, np.int32)
    counts = np.zeros(3, np.int64)
    row_sum = np.empty((n, 6))             # the pair pass's sum of each row, read by the gather
    _apply_and_list(frozen, asleep, calm, moving, sleep_flag, vel, omega, force, torque,
                    offsets, nbr, t_offsets, t_rows, mark, awake_idx, rows_idx, edge_idx, counts)
    for s in range(nsteps):
        na = counts[0]
        nr = counts[1]
        ne = counts[2]
        if not (s == 0 and start_at_force):
            # initial_integrate + displacement check
            csize = (na + nchunk - 1) // nchunk
            for c in prange(nchunk):
                dmax = 0.0
                smax = 0.0
                for a in range(c * csize, min(na, (c + 1) * csize)):
                    i = awake_idx[a]
                    im = dtf * inv_mass[i]
                    vx = vel[i, 0] + im * force[i, 0]
                    vy = vel[i, 1] + im * force[i, 1]
                    vz = vel[i, 2] + im * force[i, 2]
                    vel[i, 0] = vx; vel[i, 1] = vy; vel[i, 2] = vz
                    pos[i, 0] += dt * vx
                    pos[i, 1] += dt * vy
                    pos[i, 2] += dt * vz
                    ii = dtf * inv_inertia[i]
                    omega[i, 0] += ii * torque[i, 0]
                    omega[i, 1] += ii * torque[i, 1]
                    omega[i, 2] += ii * torque[i, 2]
                    st = (vx * vx + vy * vy + vz * vz) * (dt * dt)
                    if st > smax:
                        smax = st
                    ex = pos[i, 0] - xref[i, 0]
                    ey = pos[i, 1] - xref[i, 1]
                    ez = pos[i, 2] - xref[i, 2]
                    d2 = ex * ex + ey * ey + ez * ez
                    if d2 > dmax:
                        dmax = d2
                chunk_disp[c] = dmax
                chunk_step[c] = smax
            dmax = 0.0
            for c in range(nchunk):
                if chunk_disp[c] > dmax:
                    dmax = chunk_disp[c]
                if chunk_step[c] > max_step2:
                    max_step2 = chunk_step[c]
            if dmax > lim2:
                return s, STATUS_REBUILD, math.sqrt(max_step2)
        # forces at the new positions (pair pass), then gather + final_integrate
        for r in prange(nr):
            _pair_row(rows_idx[r], pos, vel, omega, radius, mass, inv_mass, mtype, frozen, asleep,
                      offsets, nbr, hist, pair, row_sum, p_ystar, p_gstar, p_damp,
                      p_tratio, p_mu, box_len, periodic, dt, True)
        for a in prange(na):
            i = awake_idx[a]
            fx, fy, fz, tx, ty, tz = _gather(
                i, row_sum, pos, vel, omega, radius, mass, mtype, t_offsets, t_entries,
                pair, wall_axis, wall_sign, wall_pos, wall_hist,
                wall_near, w_ystar, w_gstar, w_damp, w_tratio, w_mu, body_mass, gravity, fluid_density,
                fluid_viscosity, torque_viscosity, dt, True)
            force[i, 0] = fx; force[i, 1] = fy; force[i, 2] = fz
            torque[i, 0] = tx; torque[i, 1] = ty; torque[i, 2] = tz
            im = dtf * inv_mass[i]
            vel[i, 0] += im * fx
            vel[i, 1] += im * fy
            vel[i, 2] += im * fz
            ii = dtf * inv_inertia[i]
            omega[i, 0] += ii * tx
            omega[i, 1] += ii * ty
            omega[i, 2] += ii * tz
            if sleep_steps > 0:
                s2 = _speed2(i, vel, omega, radius)
                moving[i] = 1 if s2 >= wake_v2 else 0
                if s2 >= sleep_v2:
                    calm[i] = 0
                else:
                    calm[i] += 1
                    if calm[i] >= sleep_steps:
                        sleep_flag[i] = 2
        if sleep_steps > 0:
            for e in prange(ne):
                i = edge_idx[e]
                if _woken(i, moving, offsets, nbr, t_offsets, t_entries, t_rows, pair):
                    sleep_flag[i] = 1
            changed = False
            for a in range(na):
                if sleep_flag[awake_idx[a]] != 0:
                    changed = True
                    break
            if not changed:
                for e in range(ne):
                    if sleep_flag[edge_idx[e]] != 0:
                        changed = True
                        break
            if changed:
                _apply_and_list(frozen, asleep, calm, moving, sleep_flag, vel, omega, force, torque,
                                offsets, nbr, t_offsets, t_rows, mark, awake_idx, rows_idx, edge_idx,
                                counts)
    return nsteps, STATUS_DONE, math.sqrt(max_step2)


run_steps, run_steps_serial = compiled_twice(_run_steps_py, "run_steps_serial")


def _compute_forces_py(pos, vel, omega, force, torque, radius, mass, inv_mass, body_mass,
                       mtype, frozen, asleep, offsets, nbr, hist, t_offsets, t_entries, pair,
                       p_ystar, p_gstar, p_damp, p_tratio, p_mu,
                       wall_axis, wall_sign, wall_pos, wall_hist, wall_near,
                       w_ystar, w_gstar, w_damp, w_tratio, w_mu,
                       gravity, fluid_density, fluid_viscosity, torque_viscosity, box_len, periodic, dt):
    """Forces and torques of the current state, histories left untouched.

    Initialises ``F`` and ``T`` before the first step after particles were added or removed
    (as LAMMPS' setup, which evaluates the pair forces without updating the shear history).
    Resting particles (frozen or asleep) get zero.
    """
    n = pos.shape[0]
    row_sum = np.empty((n, 6))
    for i in prange(n):
        _pair_row(i, pos, vel, omega, radius, mass, inv_mass, mtype, frozen, asleep, offsets, nbr,
                  hist, pair, row_sum, p_ystar, p_gstar, p_damp, p_tratio, p_mu,
                  box_len, periodic, dt, False)
    for i in prange(n):
        if frozen[i] or asleep[i] != 0:
            force[i, 0] = 0.0; force[i, 1] = 0.0; force[i, 2] = 0.0
            torque[i, 0] = 0.0; torque[i, 1] = 0.0; torque[i, 2] = 0.0
            continue
        fx, fy, fz, tx, ty, tz = _gather(
            i, row_sum, pos, vel, omega, radius, mass, mtype, t_offsets, t_entries,
            pair, wall_axis, wall_sign, wall_pos, wall_hist, wall_near,
            w_ystar, w_gstar, w_damp, w_tratio, w_mu, body_mass, gravity, fluid_density,
            fluid_viscosity, torque_viscosity, dt, False)
        force[i, 0] = fx; force[i, 1] = fy; force[i, 2] = fz
        torque[i, 0] = tx; torque[i, 1] = ty; torque[i, 2] = tz


compute_forces, compute_forces_serial = compiled_twice(_compute_forces_py, "compute_forces_serial")
