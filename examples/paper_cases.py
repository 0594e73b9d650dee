"""The paper's three cases, typed in as published, in one column of the component fed past capacity.

Bui et al. give three DEM cases:

- **case 1**: uniform gravel and fines at nine size ratios d/D 0.45-0.10;
- **case 2** (bridging): fines d_m 0.349 mm, sigma 1.98; gravel D_m 7.427 mm, sigma 1.251;
- **case 3** (percolation): fines d_m 0.235 mm, sigma 1.983; gravel D_m 10.141 mm, sigma 1.462.

Each case runs on one node with a closure (the shipped one by default; ``--closure cui`` or a
``.onnx``/``.json`` file). The setup:

- gravel porosity 0.42 (the presets' bed), fine porosity 0.4 (the component's default);
- an impermeable base (a flume floor);
- 1e-6 m/s of fine solids for 100 steps of 600 s, twice what the 7 D of bed can hold.

The script prints each case's saturated surface and subsurface fine fraction, the part of the
first 10 steps' trapping that went into the subsurface, and the paper's regime criteria of
issue 10:

- case 2 bridges: subsurface <= 0.06 and surface >= 3x subsurface;
- case 3 percolates: subsurface >= 0.15 and >= surface.

With ``--figure`` it also plots beta against the volume supplied.

The throat ratio d85/D15 (``physics.throat_ratio``) is the input that tells cases 2 and 3
apart. Below the smallest throat ratio of a closure's DEM data, the closure is blended toward
free sifting (docs/design.md section 2), so there the result is an interpolation, not DEM data.
The printout marks those rows.

    python examples/paper_cases.py [--closure cui|PATH] [--figure cases.png]
"""
from __future__ import annotations

import argparse

import numpy as np
from landlab import RasterModelGrid

from bedsorting.closure import load_closure, physics
from bedsorting.components import FineSedimentInfiltrator

P_G, P_F = 0.42, 0.4
SUPPLY, DT, STEPS = 1e-6, 600.0, 100

#: name -> (gravel D_m (m), fine d_m (m), gravel sigma, fine sigma)
CASES = {f"case 1, d/D {r:g}": (0.01, 0.01 * r, 1.0, 1.0) for r in (0.45, 0.414, 0.40, 0.35, 0.30, 0.25, 0.20,
                                                                    0.154, 0.10)}
CASES["case 2 (bridging)"] = (7.427e-3, 0.349e-3, 1.251, 1.98)
CASES["case 3 (percolation)"] = (10.141e-3, 0.235e-3, 1.462, 1.983)


def bridges(beta_a, beta_s) -> bool:
    """Case 2's criterion (issue 10): subsurface <= 0.06 and surface >= 3x subsurface, saturated."""
    return bool(beta_s <= 0.06 and beta_a >= 3 * beta_s)


def percolates(beta_a, beta_s) -> bool:
    """Case 3's (and case 1's at d/D 0.1): subsurface >= 0.15 and >= surface, saturated."""
    return bool(beta_s >= 0.15 and beta_s >= beta_a)


def fed_column(closure, gravel_diameter, fine_diameter, gravel_sigma=1.0, fine_sigma=1.0, gravel_porosity=P_G,
               fine_porosity=P_F, steps=STEPS):
    """One node fed ``SUPPLY`` for ``steps`` steps of ``DT``: ``(rows, component)``, ``rows`` of shape
    (steps, 4): surface beta, subsurface beta, surface and subsurface trapping per step (m)."""
    grid = RasterModelGrid((3, 3), xy_spacing=1.0)
    grid.add_full("fine_sediment__supply_flux", SUPPLY, at="node")
    comp = FineSedimentInfiltrator(grid, gravel_diameter=gravel_diameter, fine_diameter=fine_diameter,
                                   gravel_porosity=gravel_porosity, fine_porosity=fine_porosity,
                                   gravel_gsd_sigma=gravel_sigma, fine_gsd_sigma=fine_sigma, base="impermeable",
                                   closure=closure)
    at, rows = grid.at_node, []
    for _ in range(steps):
        comp.run_one_step(DT)
        rows.append((at["bed_surface__fine_fraction"][4], at["bed_subsurface__fine_fraction"][4],
                     at["fine_sediment__surface_trapping_flux"][4] * DT,
                     at["fine_sediment__subsurface_trapping_flux"][4] * DT))
    return np.array(rows), comp


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--closure", default=None, help="cui, a .onnx or .json file (default: the shipped closure)")
    ap.add_argument("--figure", default=None, help="PNG of beta against the volume supplied")
    args = ap.parse_args(argv)
    closure = load_closure(args.closure)
    edge = getattr(closure, "free_sifting_edge", 0.0)
    free = getattr(closure, "free_sifting_ratio", physics.FREE_SIFTING_THROAT_RATIO)
    print(f"closure: {closure!r}; free sifting below d85/D15 = {free:g}, "
          f"blend from the data's edge {edge:.3g}" if edge else f"closure: {closure!r}")
    print(f"{'case':<24}{'d85/D15':>9}{'beta_a':>8}{'beta_s':>8}{'sub share':>10}  regime check")
    results = {}
    for name, (big, small, sg, sf) in CASES.items():
        t = float(physics.throat_ratio(small / big, sf, sg))
        try:
            rows, _ = fed_column(closure, big, small, sg, sf)
        except ValueError as exc:                   # outside the closure's valid ranges
            print(f"{name:<24}{t:>9.3f}  refused: {str(exc).split('nothing was changed: ')[-1][:110]}")
            continue
        results[name] = rows
        a, s = rows[-1, 0], rows[-1, 1]
        first = rows[:10, 2:].sum(axis=0)
        check = ""
        if name.startswith("case 2"):
            check = "bridges" if bridges(a, s) else "does NOT bridge (sub <= 0.06, surface >= 3x sub)"
        elif name.startswith("case 3"):
            check = "percolates" if percolates(a, s) else "does NOT percolate (sub >= 0.15 and >= surface)"
        note = "  [blend toward free sifting]" if edge and t < edge else ""
        print(f"{name:<24}{t:>9.3f}{a:>8.3f}{s:>8.3f}{first[1] / first.sum():>10.2f}  {check}{note}")
    if args.figure:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(9, 4))
        ax_a, ax_s = fig.subplots(1, 2, sharex=True)
        supplied = SUPPLY * DT * np.arange(1, STEPS + 1) * 1e3
        for name, rows in results.items():
            style = "-" if name.startswith("case 1") else "--"
            ax_a.plot(supplied, rows[:, 0], style, label=name)
            ax_s.plot(supplied, rows[:, 1], style)
        for ax, title in ((ax_a, "surface layer"), (ax_s, "subsurface layer")):
            ax.set(xlabel="fine solids supplied (mm)", ylabel="beta (-)", title=title)
        ax_a.legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(args.figure, dpi=100)
        print(f"figure: {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
