"""Train the shipped recipe on its data plus the saturated d/D 0.1 runs, and judge it beside the shipped closure.

The shipped closure has no DEM data below d/D 0.15 and blends toward free sifting, reached at
d85/D15 = 0.1 (docs/design.md section 2). Our saturated d/D 0.1 runs (docs/data/d01_bed*.csv,
one row per settled pulse) do not sift freely. This script asks what a closure trained on them
does:

1. the shipped closure data set plus the runs of ``--add`` (default: every ``docs/data/d01_*.csv``)
   as training runs (:func:`bedsorting.surrogate.pulse_data.extend_pulse_dataset`);
2. the ``closure-saturation`` pipeline preset from that data set (``--from-dataset``: training with
   the acceptance rounds, export, report), with ``closure_fit.free_sifting_ratio`` set to
   ``--ratio`` (default ``physics.CLOG_FREE_THROAT_RATIO`` = 0.05: the data's edge is now 0.1);
3. printed, shipped against candidate: the held-out replays (final split, ``beta``, worst pulse),
   the replays of the added runs (in the candidate's training data, held out from the shipped
   closure's), the held-out ``log10 zeta*`` R^2, and the issue's regime criteria on one column fed
   past capacity (``examples/paper_cases.py``: case-1 percolation at d/D 0.1, case 2 bridging,
   case 3 percolating: subsurface >= 0.15 and >= surface).

About a minute of training on two cores::

    python benchmarks/free_sifting_candidate.py [--add docs/data/d01_bed1.csv ...] [--ratio 0.05]
        [--out runs/free-sifting-candidate]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def candidate(base, add, ratio: float, out: Path) -> Path:
    """The candidate pipeline folder from the data set ``base`` grown by ``add`` (resumed when it
    exists with the same inputs)."""
    from bedsorting.surrogate.pipeline import run_pipeline
    from bedsorting.surrogate.preset import load_preset
    from bedsorting.surrogate.pulse_data import extend_pulse_dataset

    grown = extend_pulse_dataset(base, add)
    data = grown.save(out / "input")
    preset = load_preset("closure-saturation").to_dict()
    preset["closure_fit"]["free_sifting_ratio"] = ratio
    run_pipeline(load_preset(preset), out=out / "pipeline", dataset=data, echo=lambda m: None)
    return out / "pipeline"


def replays(closure, dataset, which: str) -> list[dict]:
    from bedsorting.analysis.replay import dataset_pulse_runs, replay

    rows = []
    for run in dataset_pulse_runs(dataset, which):
        s = replay(run, closure=closure, out_of_range="clip").summary()
        rows.append({"run": run.name, "split": s["final_split_error"], "beta": s["beta_error"],
                     "pulse": s["worst_pulse_error"]})
    return rows


def regimes(closure) -> dict:
    sys.path.insert(0, str(ROOT / "examples"))
    from paper_cases import CASES, bridges, fed_column, percolates

    out = {}
    for name in ("case 1, d/D 0.1", "case 2 (bridging)", "case 3 (percolation)"):
        rows, _ = fed_column(closure, *CASES[name])
        beta_a, beta_s = float(rows[-1, 0]), float(rows[-1, 1])
        out[name] = (beta_a, beta_s, (bridges if name.startswith("case 2") else percolates)(beta_a, beta_s))
    return out


def zeta_r2(folder: Path | None) -> dict:
    from bedsorting.closure import default_model_path

    card = (folder / "export" / "model_card.json") if folder else default_model_path().with_name(
        "default_closure_card.json")
    rows = json.loads(card.read_text())["metrics"]["closure_held_out_runs"]["closure_net"]
    return {k: rows[k]["r2"] for k in ("log10_zeta_surface", "log10_zeta_subsurface")}


def main(argv=None) -> int:
    from bedsorting.closure import OnnxClosure, default_dataset_path, load_closure, physics
    from bedsorting.surrogate.datasets import TabularDataset

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--add", nargs="+", default=sorted(str(p) for p in (ROOT / "docs" / "data").glob("d01_*.csv")),
                    help="closure data sets or pulse-run folders to add as training runs")
    ap.add_argument("--ratio", type=float, default=physics.CLOG_FREE_THROAT_RATIO,
                    help="closure_fit.free_sifting_ratio of the candidate")
    ap.add_argument("--out", type=Path, default=Path("runs/free-sifting-candidate"))
    args = ap.parse_args(argv)
    print(f"adding {', '.join(args.add)}; free sifting reached at d85/D15 = {args.ratio:g}")
    shipped_data = TabularDataset.load(default_dataset_path())
    folder = candidate(shipped_data, args.add, args.ratio, args.out)
    shipped, cand = load_closure(), OnnxClosure(folder / "export" / "closure.onnx")
    print(f"candidate: {folder / 'export' / 'closure.onnx'}")
    print("\nheld-out replays (final split / beta / worst pulse), shipped -> candidate")
    a, b = replays(shipped, shipped_data, "test"), replays(cand, shipped_data, "test")
    for x, y in zip(a, b):
        print(f"  {x['run']:36s} {x['split']:.3f} / {x['beta']:.3f} / {x['pulse']:.3f}  ->  "
              f"{y['split']:.3f} / {y['beta']:.3f} / {y['pulse']:.3f}")
    print("added runs (the candidate's training data), shipped -> candidate")
    for data in args.add:
        if str(data).endswith(".csv"):
            for x, y in zip(replays(shipped, data, "all"), replays(cand, data, "all")):
                print(f"  {x['run']:36s} {x['split']:.3f} / {x['beta']:.3f} / {x['pulse']:.3f}  ->  "
                      f"{y['split']:.3f} / {y['beta']:.3f} / {y['pulse']:.3f}")
    r0, r1 = zeta_r2(None), zeta_r2(folder)
    print("held-out R^2 of log10 zeta*: " + ", ".join(f"{k} {r0.get(k, np.nan):.3f} -> {r1.get(k, np.nan):.3f}"
                                                      for k in r1))
    print("regimes, one column fed past capacity (beta_a / beta_s, criterion met)")
    g0, g1 = regimes(shipped), regimes(cand)
    for name in g0:
        (a0, s0, ok0), (a1, s1, ok1) = g0[name], g1[name]
        print(f"  {name:22s} {a0:.3f} / {s0:.3f} {'met' if ok0 else 'NOT met'}  ->  "
              f"{a1:.3f} / {s1:.3f} {'met' if ok1 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
