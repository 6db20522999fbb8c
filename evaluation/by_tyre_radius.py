"""Methods' PRMSE per simulated run against its tyres' true radius scale (an experiment that reads
the simulator's truth): a method whose figures follow the radius carries a distance bias that
helps where the tyres happen to be small and hurts where they are large, and a few test runs
cannot tell that from skill.

    python evaluation/by_tyre_radius.py --data /tmp/varied_train --results /tmp/eval_old:graph_batch=old_net \\
        --results /tmp/eval_new:graph_batch=shipped,graph_no_nn=no_nn

``--results FOLDER:METHOD=LABEL,...``: a ``wmigraph evaluate`` results folder and which of its
methods to list, under which name. Prints one row per run (sorted by the radius scale), the means
over the runs with small (radius scale below 1) and large tyres, and each method's correlation of
its PRMSE minus the last method's with the radius scale.
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

from wmigraph.datasets import load_recordings
from wmigraph.sim.truth import radius_scale


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="the simulated recordings (those every results folder scored)")
    ap.add_argument("--results", action="append", required=True, help="FOLDER:METHOD=LABEL[,METHOD=LABEL...]")
    args = ap.parse_args()
    columns = {}
    for spec in args.results:
        folder, methods = spec.rsplit(":", 1)
        prmse = pd.read_csv(f"{folder}/metrics.csv").set_index(["recording", "method"])["prmse_m"]
        for item in methods.split(","):
            method, label = item.split("=")
            columns[label] = prmse.xs(method, level="method")
    recs = [r for r in load_recordings(args.data) if all(r.name in v.index for v in columns.values())]
    table = pd.DataFrame(
        {"radius_scale": [radius_scale(r) for r in recs], **{k: [v[r.name] for r in recs] for k, v in columns.items()}},
        index=[r.name for r in recs],
    ).sort_values("radius_scale")
    print(table.to_string(float_format=lambda x: f"{x:.4f}"))
    small = table.radius_scale < 1.0
    for name, rows in (("small tyres (scale < 1)", small), ("large tyres", ~small), ("all", small | ~small)):
        means = ", ".join(f"{k} {table[k][rows].mean():.4f}" for k in columns)
        print(f"{name}: {int(rows.sum())} runs: {means}")
    last = list(columns)[-1]
    for k in list(columns)[:-1]:
        r = np.corrcoef(table[k] - table[last], table.radius_scale)[0, 1]
        print(f"correlation of {k} - {last} with the radius scale: {r:+.2f}")


if __name__ == "__main__":
    main()
