"""Sleeping: settled particles stop costing (docs/design.md section 3).

A particle that has come to rest is put to sleep: it is no longer integrated, and its pairs
with other resting particles (asleep or frozen) are no longer evaluated; their tangential
histories are kept.  Awake neighbours evaluate their pairs with it as usual: to them it is a
grain at rest, like the frozen gravel.  Off unless ``Simulation(sleep=Sleep(...))``.

Falling asleep.  An awake particle of diameter ``d`` is *quiet* after a step when

    |v| < u_s   and   |omega| d/2 < u_s,        u_s = speed * sqrt(g d)

(``speed`` a Froude number, ``g = |gravity|``, 9.81 m/s2 without gravity: one value serves
0.2 mm fines and 1 cm gravel; ``d`` is the smallest diameter present, one threshold for
all).  After ``time`` seconds of consecutive quiet steps it falls
asleep: velocity, spin, force and torque are set to zero.  An unsupported grain cannot stay
quiet that long (gravity changes its speed by ``g' time``), so only supported grains sleep.

Waking.  A sleeping particle wakes (and starts from rest) after a step in which it touches
a particle faster than ``wake * u_s``: a grain landing on it, or a support starting to move
(at that speed a contact's overlap of a micrometre takes hundreds of steps to open, so a
support that leaves is seen while it still touches).  For one step the sleeper meets the
newcomer as a grain at rest.  A woken grain starts at rest and wakes the grains it touches
only if it then moves faster than ``wake * u_s``: the wake spreads as far as the disturbance
does, as Chrono's and Box2D's sleeping, but without islands (a bed is one island, which
would keep every grain awake while fines rain on it).  The margin ``wake`` between the two
speeds keeps the creep of woken grains re-seating themselves from waking a whole pile (with
``wake = 1`` one 2 mm fine landing on a pile of 200 woke 194 of them).

What it cannot see: a change of load on a sleeping grain from grains that are themselves
quiet (slow creep under a slowly growing load).  Both are below the resolution the
speed threshold sets; the pulse experiments' validation (``benchmarks/sleeping_check.py``)
measures what sleeping changes.

Every decision is taken per particle from the velocities and contacts at the end of a step
and applied after it, so results are bit-identical for any thread count and across a
checkpoint and restart.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

__all__ = ["Sleep"]


@dataclass(frozen=True)
class Sleep:
    """Sleeping criteria (module doc).

    Parameters
    ----------
    speed : float
        Froude number of the quiet speed ``u_s = speed sqrt(g d)`` (and of the surface speed
        of the spin).  Default 1e-3: 0.12 mm/s for a 1.5 mm fine, about 1/1000 of its
        settling velocity in water and 1/50 of the pulse protocol's settling speed; a pile put
        to sleep carries its weight to 1e-3.  At 1e-2 grains fall asleep a little before their
        contacts have taken the full load (a pile carries 98.4 % of its weight); pulse outcomes
        do not change (``benchmarks/sleeping_check.py``: 13 runs at d/D 0.15-0.45 within the
        bed-to-bed spread, no systematic shift) at half the cost where fines percolate, which
        is why the ``closure-saturation`` preset sleeps at 1e-2.
    time : float, s
        How long a particle must stay quiet before it falls asleep (default 0.05 s: about
        4 ``sqrt(d/g)`` for a 1.5 mm fine, and hundreds of contact durations).
    wake : float
        A sleeper wakes when it touches a grain faster than ``wake`` times the quiet speed
        (default 10: 1.2 mm/s for a 1.5 mm fine at the default speed, about 1/100 of its
        settling velocity).
    """

    speed: float = 1.0e-3
    time: float = 0.05
    wake: float = 10.0

    def __post_init__(self):
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"Sleep.speed = {self.speed!r} is invalid: must be a Froude number > 0")
        if not (math.isfinite(self.time) and self.time > 0):
            raise ValueError(f"Sleep.time = {self.time!r} is invalid: must be > 0 s")
        if not (math.isfinite(self.wake) and self.wake >= 1):
            raise ValueError(f"Sleep.wake = {self.wake!r} is invalid: must be >= 1 (times the quiet speed)")

    def to_dict(self) -> dict:
        return asdict(self)

    def speed_threshold(self, diameter: float, gravity: float) -> float:
        """``u_s`` (m/s) of a grain of ``diameter`` (m) under ``gravity`` (m/s2; 0: 9.81)."""
        return self.speed * math.sqrt((gravity if gravity > 0 else 9.81) * diameter)

    def steps(self, dt: float) -> int:
        """Quiet steps before sleeping at time step ``dt`` (at least one)."""
        return max(1, int(round(self.time / dt)))
