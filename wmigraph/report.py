"""The results report (markdown, paper-style tables) and figures. Reads metrics; computes nothing new."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

# The WMINet paper's own results on its two ROSbot-XL test trajectories (Tables 3 and 4), for reference.
PAPER_TABLE3 = {
    "WMIN (model-based)": [(186.63, 99.00), (168.35, 99.00), (177.49, 99.00)],
    "MoRPINet (baseline)": [(3.70, 32.04), (3.20, 31.16), (3.45, 31.60)],
    "WMINet": [(1.37, 11.50), (1.71, 14.15), (1.54, 12.91)],
}
PAPER_TABLE4 = {"WMINet": [1.37, 1.71, 1.54], "WMINet+WC": [0.94, 1.35, 1.16]}
TABLE3_METHODS = {"wmin_2d": "WMIN (model-based)", "morpinet": "MoRPINet (baseline)", "wminet": "WMINet"}
#: Methods whose error runs to kilometres are left off the trajectory overlay (as in the paper's figure).
OVERLAY_LIMIT_FACTOR = 3.0


def summary_number(v: float) -> str:
    """Console tables: centimetre-level errors need four decimals, kilometre-level ones none."""
    return f"{v:.4f}" if abs(v) < 1 else f"{v:.3f}" if abs(v) < 1000 else f"{v:.0f}"


def _fmt(v, digits=2):
    return "n/a" if v is None or (isinstance(v, float) and np.isnan(v)) else f"{v:.{digits}f}"


def _paper_ref(values, i, rec, n_recs):
    """The paper's figure for row ``i``: per trajectory only when there are two recordings as in the
    paper, always for the average row."""
    j = 2 if rec == "Average" else i
    if rec != "Average" and n_recs != 2:
        return ("", "") if isinstance(values[0], tuple) else ""
    v = values[j]
    return (_fmt(v[0]), _fmt(v[1])) if isinstance(v, tuple) else _fmt(v)


def write_report(path: Path, table: pd.DataFrame, methods: list[str], refused=()) -> None:
    recs = list(dict.fromkeys(table["recording"]))
    by = table.set_index(["method", "recording"])
    lines = ["# wmigraph evaluation report", "",
             "Metrics on the vehicle reference point, from the ground truth's first position and yaw. PRMSE and TDE as the",
             "WMINet paper (eqs. 26-27; D = distance travelled); ATE from evo (unaligned, SE(2)-aligned); RPE over 1 m / 10 m.",
             "The paper's figures are for its own ROSbot-XL recordings, not these: a reference for scale, not a comparison.",
             "Simulated recordings are scored against the simulator's noise-free truth (`truth.csv`): their RTK-like",
             "gt.csv carries 1.5 cm per axis of correlated noise, on which a perfect trajectory scores about 3.4 cm PRMSE.",
             "`PRMSE vs gt.csv` gives that figure too.", ""]
    lines += ["## Table 3 layout: model-based and learning baselines", "",
              "| Method | Trajectory | PRMSE [m] | TDE [%] | paper PRMSE [m] | paper TDE [%] |", "|---|---|---|---|---|---|"]
    for method, label in TABLE3_METHODS.items():
        if method not in methods:
            continue
        paper = PAPER_TABLE3[label]
        for i, rec in enumerate(recs + ["Average"]):
            if rec == "Average":
                sub = table[table.method == method]
                prmse, tde = sub.prmse_m.mean(), sub.tde_pct.mean()
            else:
                prmse, tde = by.loc[(method, rec), "prmse_m"], by.loc[(method, rec), "tde_pct"]
            ref_txt = _paper_ref(paper, i, rec, len(recs))
            lines.append(f"| {label if i == 0 else ''} | {rec} | {_fmt(prmse)} | {_fmt(tde)} | {ref_txt[0]} | {ref_txt[1]} |")
    if "wminet" in methods and "wminet_wc" in methods:
        lines += ["", "## Table 4 layout: WMINet with and without the wheelbase constraint", "",
                  "| Trajectory | WMINet PRMSE [m] | WMINet+WC PRMSE [m] | improvement [%] | paper: WMINet / +WC / improvement |",
                  "|---|---|---|---|---|"]
        for i, rec in enumerate(recs + ["Average"]):
            if rec == "Average":
                a, b = table[table.method == "wminet"].prmse_m.mean(), table[table.method == "wminet_wc"].prmse_m.mean()
            else:
                a, b = by.loc[("wminet", rec), "prmse_m"], by.loc[("wminet_wc", rec), "prmse_m"]
            pa, pb = _paper_ref(PAPER_TABLE4["WMINet"], i, rec, len(recs)), _paper_ref(PAPER_TABLE4["WMINet+WC"], i, rec, len(recs))
            ref = f"{pa} / {pb} / {100 * (float(pa) - float(pb)) / float(pa):.1f}" if pa else ""
            lines.append(f"| {rec} | {_fmt(a)} | {_fmt(b)} | {_fmt(100 * (a - b) / a, 1)} | {ref} |")
    lines += ["", "## Every method, averaged over the recordings", "",
              "| method | PRMSE [m] | TDE [%] | ATE [m] | ATE SE(2)-aligned [m] | RPE 1 m [m] | RPE 10 m [m] | final error [m] | final error [%] | runtime [s] | PRMSE vs gt.csv [m] |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    mean = table.groupby("method", sort=False).mean(numeric_only=True)
    for method in methods:
        r = mean.loc[method]
        lines.append(f"| {method} | {_fmt(r.prmse_m, 3)} | {_fmt(r.tde_pct)} | {_fmt(r.ate_m, 3)} | {_fmt(r.ate_aligned_m, 3)} | "
                     f"{_fmt(r.rpe_1m_m, 3)} | {_fmt(r.rpe_10m_m, 3)} | {_fmt(r.final_err_m, 3)} | {_fmt(r.final_err_pct)} | "
                     f"{_fmt(r.runtime_s)} | {_fmt(r.prmse_rtk_m, 3)} |")
    lines += _ablation_lines(table, methods, mean)
    failed = table[table.status == "failed"] if "status" in table else table.iloc[:0]
    if len(failed) or len(refused):
        lines += ["", "## What failed", "",
                  "Averages above leave these out (a failed method's mean is over the recordings it finished).", "",
                  "| recording | method | reason |", "|---|---|---|"]
        lines += [f"| {name} | (not evaluated) | {reason} |" for name, reason in refused]
        lines += [f"| {r.recording} | {r.method} | {r.reason} |" for r in failed.itertuples()]
    notes = table[table.notes.fillna("") != ""] if "notes" in table else table.iloc[:0]
    if len(notes):
        lines += ["", "## Network inputs: clamped variances, gated steps", "", "| recording | method | note |", "|---|---|---|"]
        lines += [f"| {r.recording} | {r.method} | {r.notes} |" for r in notes.itertuples()]
    lines += ["", "Per-recording values: `metrics.csv`. Trajectories (TUM): `trajectories/`. Figures: `figures/`.", ""]
    path.write_text("\n".join(lines))


#: Graph ablations: method -> the factor family it leaves out.
ABLATIONS = {"graph_no_wc": "wheelbase distance", "graph_no_imu": "IMU preintegration (and the poses it needs)",
             "graph_no_nn": "network displacements", "graph_no_physics": "rolling / non-holonomic / zero velocity / radius and slip",
             "graph_no_heading": "chassis-gyro axle direction",
             "graph_no_gate": "the gate on network steps (every step kept)"}


def _ablation_lines(table, methods, mean) -> list[str]:
    if "graph_batch" not in methods:
        return []
    base = mean.loc["graph_batch"]
    lines = ["", "## What each factor family contributes (graph ablations)", "",
             "| method | left out | PRMSE [m] | change vs graph_batch | final error [%] |", "|---|---|---|---|---|",
             f"| graph_batch | nothing | {_fmt(base.prmse_m, 4)} | | {_fmt(base.final_err_pct)} |"]
    for m, what in ABLATIONS.items():
        if m in methods:
            r = mean.loc[m]
            lines.append(f"| {m} | {what} | {_fmt(r.prmse_m, 4)} | {_fmt(100 * (r.prmse_m - base.prmse_m) / base.prmse_m, 0)} % | "
                         f"{_fmt(r.final_err_pct)} |")
    return lines


def write_figures(folder: Path, recs, trajectories: dict, table: pd.DataFrame, methods: list[str]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for rec in recs:
        gt = rec.ground_truth
        span = np.ptp(gt.score_xy_n_m, axis=0).max()
        centre = gt.score_xy_n_m.mean(axis=0)
        fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(13, 5))
        ax.plot(gt.score_xy_n_m[:, 0], gt.score_xy_n_m[:, 1], "k-", lw=2, label="ground truth")
        left_off = []
        colors = plt.get_cmap("tab10")
        for i, m in enumerate(methods):
            if (rec.name, m) not in trajectories:  # failed: listed in the report
                continue
            xy = trajectories[(rec.name, m)].xy_n_m
            err = np.linalg.norm(xy - gt.score_xy_n_m, axis=1)
            ax_err.semilogy(gt.t_s, np.maximum(err, 1e-4), lw=1, label=m, color=colors(i % 10))
            if np.abs(xy - centre).max() > OVERLAY_LIMIT_FACTOR * span:
                left_off.append(m)
                continue
            ax.plot(xy[:, 0], xy[:, 1], lw=1, label=m, color=colors(i % 10))
        title = f"{rec.name}: trajectories"
        if left_off:
            title += f"\n(off the chart: {', '.join(left_off)})"
        ax.set(title=title, xlabel="east [m]", ylabel="north [m]")
        ax.axis("equal")
        ax.legend(fontsize=7)
        ax_err.set(title="horizontal position error", xlabel="time [s]", ylabel="error [m]")
        ax_err.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(folder / f"{rec.name}.png", dpi=110)
        plt.close(fig)
    mean = table.groupby("method", sort=False).prmse_m.mean().reindex(methods)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.bar(mean.index, mean.values)
    ax.set_yscale("log")
    ax.set(title="PRMSE per method (mean over recordings)", ylabel="PRMSE [m]")
    plt.setp(ax.get_xticklabels(), rotation=30, ha="right")
    fig.tight_layout()
    fig.savefig(folder / "prmse_by_method.png", dpi=110)
    plt.close(fig)
