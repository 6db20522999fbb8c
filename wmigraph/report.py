"""The results report (markdown, paper-style tables) and figures. Reads metrics; computes nothing new."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from wmigraph.metrics import travelled_m  # noqa: E402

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
#: Error curves are drawn on a log axis, from this floor [m].
ERROR_FLOOR_M = 1e-3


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


def _figure_links(figures, suffix: str, recs, caption: str) -> list[str]:
    """Markdown links to ``figures/<recording><suffix>.png`` that were written, under a caption."""
    names = [f"{r}{suffix}.png" for r in recs if f"{r}{suffix}.png" in set(figures)]
    if not names:
        return []
    return ["", caption, ""] + [f"![{n[:-4]}](figures/{n})" for n in names]


def write_report(
    path: Path,
    table: pd.DataFrame,
    methods: list[str],
    refused=(),
    outages: pd.DataFrame | None = None,
    figures=(),
    calibration: pd.DataFrame | None = None,
) -> None:
    """``report.md``: the paper's table layouts, every method's means, the ablations, consistency,
    outages, what the GNSS graphs calibrated (``calibration``: ``calibration.csv``'s rows) and
    failures, each with the figures (``figures``: file names under ``figures/``) that belong to it
    linked under its table."""
    recs = list(dict.fromkeys(table["recording"]))
    by = table.set_index(["method", "recording"])
    lines = [
        "# wmigraph evaluation report",
        "",
        "Metrics on the vehicle reference point, from the ground truth's first position and yaw. PRMSE and TDE as the",
        "WMINet paper (eqs. 26-27; D = distance travelled); ATE from evo (unaligned, SE(2)-aligned); RPE over 1 m / 10 m.",
        "The paper's figures are for its own ROSbot-XL recordings, not these: a reference for scale, not a comparison.",
        "Simulated recordings are scored against the simulator's noise-free truth (`truth.csv`): their RTK-like",
        "gt.csv carries 1.5 cm per axis of correlated noise, on which a perfect trajectory scores about 3.4 cm PRMSE.",
        "`PRMSE vs gt.csv` gives that figure too.",
        "",
    ]
    lines += [
        "## Table 3 layout: model-based and learning baselines",
        "",
        "| Method | Trajectory | PRMSE [m] | TDE [%] | paper PRMSE [m] | paper TDE [%] |",
        "|---|---|---|---|---|---|",
    ]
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
            lines.append(
                f"| {label if i == 0 else ''} | {rec} | {_fmt(prmse)} | {_fmt(tde)} | {ref_txt[0]} | {ref_txt[1]} |"
            )
    if "wminet" in methods and "wminet_wc" in methods:
        lines += [
            "",
            "## Table 4 layout: WMINet with and without the wheelbase constraint",
            "",
            "| Trajectory | WMINet PRMSE [m] | WMINet+WC PRMSE [m] | improvement [%] | paper: WMINet / +WC / improvement |",
            "|---|---|---|---|---|",
        ]
        for i, rec in enumerate(recs + ["Average"]):
            if rec == "Average":
                a, b = table[table.method == "wminet"].prmse_m.mean(), table[table.method == "wminet_wc"].prmse_m.mean()
            else:
                a, b = by.loc[("wminet", rec), "prmse_m"], by.loc[("wminet_wc", rec), "prmse_m"]
            pa, pb = (
                _paper_ref(PAPER_TABLE4["WMINet"], i, rec, len(recs)),
                _paper_ref(PAPER_TABLE4["WMINet+WC"], i, rec, len(recs)),
            )
            ref = f"{pa} / {pb} / {100 * (float(pa) - float(pb)) / float(pa):.1f}" if pa else ""
            lines.append(f"| {rec} | {_fmt(a)} | {_fmt(b)} | {_fmt(100 * (a - b) / a, 1)} | {ref} |")
    lines += [
        "",
        "## Every method, averaged over the recordings",
        "",
        "| method | PRMSE [m] | TDE [%] | ATE [m] | ATE SE(2)-aligned [m] | RPE 1 m [m] | RPE 10 m [m] | final error [m] | final error [%] | runtime [s] | PRMSE vs gt.csv [m] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    mean = table.groupby("method", sort=False).mean(numeric_only=True)
    for method in methods:
        r = mean.loc[method]
        lines.append(
            f"| {method} | {_fmt(r.prmse_m, 3)} | {_fmt(r.tde_pct)} | {_fmt(r.ate_m, 3)} | {_fmt(r.ate_aligned_m, 3)} | "
            f"{_fmt(r.rpe_1m_m, 3)} | {_fmt(r.rpe_10m_m, 3)} | {_fmt(r.final_err_m, 3)} | {_fmt(r.final_err_pct)} | "
            f"{_fmt(r.runtime_s)} | {_fmt(r.prmse_rtk_m, 3)} |"
        )
    lines += _figure_links(
        figures,
        "",
        recs,
        "Per recording: the ground truth, the best comparison method on it, WMINet+WC and "
        "the graph (smoothed and online); beside it the error over the distance travelled with the "
        "smoothed graph's 3-sigma envelope.",
    )
    lines += _ablation_lines(table, methods, mean)
    if "graph_batch" in methods:
        lines += _figure_links(
            figures, "_ablations", recs, "The graph against its ablations, error over the distance travelled:"
        )
    nees = _nees_lines(table, methods)
    lines += nees
    if nees:
        lines += _figure_links(
            figures,
            "_envelope",
            recs,
            "Each covariance-reporting method's error against its own 3-sigma "
            "envelope" + ("; GNSS outages shaded:" if outages is not None else ":"),
        )
    if outages is not None:
        lines += _outage_lines(outages, methods)
    if calibration is not None and len(calibration):
        lines += _calibration_lines(calibration, methods)
        lines += _figure_links(
            figures,
            "_calibration",
            recs,
            "How each online estimate converged (value and 2-sigma band every minute; the smoothed "
            "estimate at the end as a line):",
        )
    failed = table[table.status == "failed"] if "status" in table else table.iloc[:0]
    if len(failed) or len(refused):
        lines += [
            "",
            "## What failed",
            "",
            "Averages above leave these out (a failed method's mean is over the recordings it finished).",
            "",
            "| recording | method | reason |",
            "|---|---|---|",
        ]
        lines += [f"| {name} | (not evaluated) | {reason} |" for name, reason in refused]
        lines += [f"| {r.recording} | {r.method} | {r.reason} |" for r in failed.itertuples()]
    notes = table[table.notes.fillna("") != ""] if "notes" in table else table.iloc[:0]
    if len(notes):
        lines += [
            "",
            "## Network inputs: clamped variances, gated steps",
            "",
            "| recording | method | note |",
            "|---|---|---|",
        ]
        lines += [f"| {r.recording} | {r.method} | {r.notes} |" for r in notes.itertuples()]
    lines += _figure_links(
        figures,
        "_others",
        recs,
        "## The other methods\n\nTrajectories and error over the distance "
        "travelled of the methods not in the figures above:",
    )
    if "prmse_by_method.png" in set(figures):
        lines += ["", "![PRMSE per method](figures/prmse_by_method.png)"]
    lines += ["", "Per-recording values: `metrics.csv`. Trajectories (TUM): `trajectories/`. Figures: `figures/`.", ""]
    path.write_text("\n".join(lines))


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def _envelope_figure(rec, trajectories: dict, methods, outages) -> bytes | None:
    """Horizontal error of each method that reports a covariance, with its 3-sigma envelope (3 x the
    square root of the covariance's larger eigenvalue, at the epochs where it was sampled)."""
    gt = rec.ground_truth
    with_cov = [
        m
        for m in methods
        if (rec.name, m) in trajectories
        and trajectories[(rec.name, m)].cov_xy_m2 is not None
        and np.isfinite(trajectories[(rec.name, m)].cov_xy_m2).all(axis=(1, 2)).any()
    ]
    if not with_cov:
        return None
    fig, axes = plt.subplots(len(with_cov), 1, figsize=(10, 2.6 * len(with_cov)), sharex=True, squeeze=False)
    for ax, m in zip(axes[:, 0], with_cov):
        traj = trajectories[(rec.name, m)]
        err = np.linalg.norm(traj.xy_n_m - gt.score_xy_n_m, axis=1)
        ok = np.isfinite(traj.cov_xy_m2).all(axis=(1, 2))
        sigma = np.sqrt(np.maximum(np.linalg.eigvalsh(traj.cov_xy_m2[ok])[:, -1], 0.0))
        ax.plot(gt.t_s, err, lw=1, label=f"{m}: error")
        ax.plot(gt.t_s[ok], 3 * sigma, "k--", lw=1, label="3 sigma")
        for a, b in outages if outages is not None else []:
            ax.axvspan(a, b, color="0.85", lw=0)
        ax.set(ylabel="error [m]")
        ax.legend(fontsize=7, loc="upper left")
    axes[0, 0].set_title(
        f"{rec.name}: horizontal error and the graph's 3-sigma envelope"
        + ("; GNSS outages shaded" if outages is not None and len(outages) else "")
    )
    axes[-1, 0].set(xlabel="time [s]")
    fig.tight_layout()
    return _png(fig)


def _nees_lines(table: pd.DataFrame, methods) -> list[str]:
    """Consistency of the methods that report a position covariance: mean NEES (ideal 2) and the
    fraction of epochs inside the 99 % ellipse; outside 0.5-2x the ideal, by how much."""
    if "nees_mean" not in table or not table.nees_mean.notna().any():
        return []
    lines = [
        "",
        "## Consistency of the reported covariance",
        "",
        "Horizontal position error squared, normalised by the method's own marginal covariance (sampled every 5 s), "
        "mean over the recordings: ideal 2, and 99 % of epochs inside the 99 % ellipse.",
        "",
        "| method | mean NEES | inside 99 % ellipse | verdict |",
        "|---|---|---|---|",
    ]
    mean = table.groupby("method", sort=False)[["nees_mean", "nees_inside_99"]].mean()
    for m in methods:
        if m not in mean.index or not np.isfinite(mean.loc[m, "nees_mean"]):
            continue
        nees, inside = mean.loc[m, "nees_mean"], mean.loc[m, "nees_inside_99"]
        ratio = nees / 2.0
        verdict = (
            "consistent (0.5-2x)"
            if 0.5 <= ratio <= 2
            else f"over-confident: covariance {ratio:.3g}x too small"
            if ratio > 2
            else f"under-confident: covariance {1 / ratio:.3g}x too large"
        )
        lines.append(f"| {m} | {_fmt(nees, 3)} | {_fmt(inside, 3)} | {verdict} |")
    return lines


def _outage_lines(outages: pd.DataFrame, methods) -> list[str]:
    """Mean over the outages of every recording, per method (online methods are their own rows)."""
    lines = [
        "",
        "## GNSS outages",
        "",
        "Methods were handed the GNSS fixes outside the outages only; errors at the epochs inside them "
        "(`outages.csv`: per recording and outage). `_isam2`: the online estimate as each epoch arrived.",
        "",
    ]
    if not len(outages):
        return lines + ["No outage ended inside a recording.", ""]
    lines += [
        "| method | outages | mean distance [m] | mean max error [m] | mean final error [m] | mean max error [% of distance] |",
        "|---|---|---|---|---|---|",
    ]
    g = outages.groupby("method", sort=False)
    for m in methods:
        if m in g.groups:
            o = g.get_group(m)
            lines.append(
                f"| {m} | {len(o)} | {_fmt(o.distance_m.mean(), 1)} | {_fmt(o.max_err_m.mean(), 3)} | "
                f"{_fmt(o.final_err_m.mean(), 3)} | {_fmt(o.max_err_pct.mean(), 2)} |"
            )
    return lines


#: Minutes after which report.md shows an online calibration (and at the end).
CONVERGENCE_MIN = (1, 2, 5, 10)


def _calibration_lines(cal: pd.DataFrame, methods) -> list[str]:
    """What the GNSS graphs estimated of the vehicle: each method's last estimate +- its standard
    deviation per recording, and how the online ones converged (the estimate every minute, a few
    of them shown)."""
    order = [m for m in methods if m in set(cal.method)]
    last = cal.sort_values("t_s", kind="stable").groupby(["recording", "quantity", "method"], sort=False).tail(1)
    cell = {(r.recording, r.quantity, r.method): f"{r.value:.5g} +- {r.std:.2g}" for r in last.itertuples()}
    units = dict(zip(cal.quantity, cal.unit, strict=False))
    lines = [
        "",
        "## What the GNSS graphs estimated of the vehicle",
        "",
        "The last estimate of each method +- its standard deviation (`calibration.csv`; the online ones every minute).",
        "",
        "| recording | quantity [unit] | " + " | ".join(order) + " |",
        "|---|---|" + "---|" * len(order),
    ]
    for rec, quantity in dict.fromkeys(zip(cal.recording, cal.quantity, strict=False)):
        cells = " | ".join(cell.get((rec, quantity, m), "") for m in order)
        lines.append(f"| {rec} | {quantity} [{units[quantity]}] | {cells} |")
    online = [m for m in order if cal[cal.method == m].groupby(["recording", "quantity"]).size().max() > 1]
    for m in online:
        sub = cal[cal.method == m]
        lines += [
            "",
            f"How `{m}` converged (the estimate +- its std as it stood then):",
            "",
            "| recording | quantity | " + " | ".join(f"{n} min" for n in CONVERGENCE_MIN) + " | end |",
            "|---|---|" + "---|" * (len(CONVERGENCE_MIN) + 1),
        ]
        for (rec, quantity), g in sub.groupby(["recording", "quantity"], sort=False):
            g = g.sort_values("t_s", kind="stable")
            t0 = g.t_s.iloc[0]
            # A minute the recording did not reach stays empty (its last estimate is the end column).
            at = [g[g.t_s <= t0 + 60.0 * n] if g.t_s.iloc[-1] >= t0 + 60.0 * n else g.iloc[:0] for n in CONVERGENCE_MIN]
            cells = [f"{x.value.iloc[-1]:.5g} +- {x['std'].iloc[-1]:.2g}" if len(x) else "" for x in at]
            lines.append(
                f"| {rec} | {quantity} | {' | '.join(cells)} | {g.value.iloc[-1]:.5g} +- {g['std'].iloc[-1]:.2g} |"
            )
    return lines


def _calibration_figure(rec_name: str, cal: pd.DataFrame) -> bytes | None:
    """Every online estimate of one recording over time with its 2-sigma band, one panel per
    quantity, the smoothed (single) estimates at the end as lines; None without an online one."""
    sub = cal[cal.recording == rec_name]
    counts = sub.groupby(["method", "quantity"]).size()
    if not len(counts) or counts.max() < 2:
        return None
    quantities = list(dict.fromkeys(sub.quantity))
    fig, axes = plt.subplots(len(quantities), 1, figsize=(8, 1.9 * len(quantities)), sharex=True, squeeze=False)
    for ax, q in zip(axes[:, 0], quantities, strict=True):
        for i, (method, g) in enumerate(sub[sub.quantity == q].groupby("method", sort=False)):
            g = g.sort_values("t_s", kind="stable")
            color = f"C{i}"
            if len(g) > 1:
                ax.plot(g.t_s, g.value, "o-", ms=3, color=color, label=method)
                ax.fill_between(g.t_s, g.value - 2 * g["std"], g.value + 2 * g["std"], color=color, alpha=0.2)
            else:
                ax.axhline(g.value.iloc[0], color=color, ls="--", label=f"{method} (end)")
        ax.set_ylabel(f"{q}\n[{sub[sub.quantity == q].unit.iloc[0]}]", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="best")
    axes[0, 0].set_title(f"{rec_name}: calibration as it converged (2-sigma band)")
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    return _png(fig)


#: Graph ablations: method -> the factor family it leaves out.
ABLATIONS = {
    "graph_no_wc": "wheelbase distance",
    "graph_no_imu": "IMU preintegration (and the poses it needs)",
    "graph_no_nn": "network displacements",
    "graph_no_physics": "rolling / non-holonomic / zero velocity / radius and slip",
    "graph_no_heading": "chassis-gyro axle direction",
    "graph_no_gate": "the gate on network steps (every step kept)",
}


def _ablation_lines(table, methods, mean) -> list[str]:
    if "graph_batch" not in methods:
        return []
    base = mean.loc["graph_batch"]
    lines = [
        "",
        "## What each factor family contributes (graph ablations)",
        "",
        "| method | left out | PRMSE [m] | change vs graph_batch | final error [%] |",
        "|---|---|---|---|---|",
        f"| graph_batch | nothing | {_fmt(base.prmse_m, 4)} | | {_fmt(base.final_err_pct)} |",
    ]
    for m, what in ABLATIONS.items():
        if m in methods:
            r = mean.loc[m]
            lines.append(
                f"| {m} | {what} | {_fmt(r.prmse_m, 4)} | {_fmt(100 * (r.prmse_m - base.prmse_m) / base.prmse_m, 0)} % | "
                f"{_fmt(r.final_err_pct)} |"
            )
    return lines


#: The graph pairs (smoothed, online) a headline figure shows: the first present in a recording's results.
HEADLINE_GRAPHS = [
    ("graph_batch", "graph_isam2"),
    ("graph_gnss", "graph_gnss_isam2"),
    ("graph_chassis", "graph_chassis_isam2"),
    ("graph_chassis_gnss", "graph_chassis_gnss_isam2"),
]
#: Styles of the headline figure's lines: no two alike (colour and dash both differ).
HEADLINE_STYLES = {
    "ground truth": ("black", "-"),
    "baseline": ("tab:blue", "-."),
    "wminet_wc": ("tab:purple", ":"),
    "smoothed": ("tab:red", "-"),
    "online": ("tab:orange", "--"),
}
#: For figures with more methods: colour x dash pairs, never repeating within a figure of up to 40 lines.
_COLOURS = list(plt.get_cmap("tab10").colors)
_DASHES = ["-", "--", "-.", ":"]


def _style(i: int) -> tuple:
    return _COLOURS[i % 10], _DASHES[(i // 10) % 4]


def headline_methods(rec_name: str, trajectories: dict, table: pd.DataFrame, methods: list[str]) -> dict[str, str]:
    """Role -> method of a recording's headline figure: the best comparison method on it (lowest
    PRMSE among those that are neither a graph nor WMINet+WC), WMINet+WC, and the first graph pair
    of :data:`HEADLINE_GRAPHS` (smoothed and online) that succeeded; roles without one are left out."""
    done = [m for m in methods if (rec_name, m) in trajectories]
    rows = table[(table.recording == rec_name) & table.method.isin(done)].set_index("method").prmse_m
    baselines = [m for m in done if not m.startswith("graph") and m != "wminet_wc" and np.isfinite(rows.get(m, np.nan))]
    roles = {}
    if baselines:
        roles["baseline"] = min(baselines, key=lambda m: rows[m])
    if "wminet_wc" in done:
        roles["wminet_wc"] = "wminet_wc"
    pair = next((p for p in HEADLINE_GRAPHS if p[0] in done or p[1] in done), None)
    if pair:
        roles.update({role: m for role, m in zip(("smoothed", "online"), pair) if m in done})
    return roles


def _truth_track(ax, truth: np.ndarray, title: str) -> None:
    """The ground truth on top of the methods' tracks, its start and end marked, equal axes."""
    colour, dash = HEADLINE_STYLES["ground truth"]
    ax.plot(truth[:, 0], truth[:, 1], color=colour, ls=dash, lw=1.0, zorder=10, label="ground truth")
    ax.plot(*truth[0], marker="o", color="tab:green", ms=8, ls="none", zorder=11, label="start")
    ax.plot(*truth[-1], marker="s", color=colour, ms=7, ls="none", zorder=11, label="end (x: each method's end)")
    ax.set(title=title, xlabel="east [m]", ylabel="north [m]")
    ax.set_aspect("equal", adjustable="datalim")


def headline_figure(rec, trajectories: dict, table: pd.DataFrame, methods: list[str]):
    """Trajectories (ground truth on top, start and end marked, equal axes) and the error over the
    distance travelled, with the smoothed graph's 3-sigma envelope when it reports a covariance."""
    gt = rec.ground_truth
    truth = gt.score_xy_n_m
    dist = travelled_m(truth)
    roles = headline_methods(rec.name, trajectories, table, methods)
    span = max(np.ptp(truth, axis=0).max(), 1e-3)
    centre = truth.mean(axis=0)
    fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(13, 5.6))
    left_off = []
    for role, m in roles.items():
        colour, dash = HEADLINE_STYLES[role]
        traj = trajectories[(rec.name, m)]
        err = np.linalg.norm(traj.xy_n_m - truth, axis=1)
        label = f"{m} (best baseline)" if role == "baseline" else m
        # Log scale: centimetre-level graphs and metre-level networks on one axis, floored at 1 mm.
        ax_err.semilogy(dist, np.maximum(err, ERROR_FLOOR_M), color=colour, ls=dash, lw=1.3, label=label)
        if role == "smoothed" and traj.cov_xy_m2 is not None:
            ok = np.isfinite(traj.cov_xy_m2).all(axis=(1, 2))
            if ok.any():
                sigma = np.sqrt(np.maximum(np.linalg.eigvalsh(traj.cov_xy_m2[ok])[:, -1], 0.0))
                ax_err.fill_between(
                    dist[ok],
                    ERROR_FLOOR_M,
                    np.maximum(3 * sigma, ERROR_FLOOR_M),
                    color=colour,
                    alpha=0.15,
                    lw=0,
                    label=f"{m}: 3 sigma",
                )
        if np.abs(traj.xy_n_m - centre).max() > OVERLAY_LIMIT_FACTOR * span:
            left_off.append(m)
            continue
        ax.plot(traj.xy_n_m[:, 0], traj.xy_n_m[:, 1], color=colour, ls=dash, lw=1.3)
        ax.plot(*traj.xy_n_m[-1], marker="x", color=colour, ms=7, ls="none")
    _truth_track(ax, truth, f"{rec.name}" + (f" (off the chart: {', '.join(left_off)})" if left_off else ""))
    ax_err.set(
        title="horizontal error over the distance travelled", xlabel="distance travelled [m]", ylabel="error [m]"
    )
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax_err.get_legend_handles_labels()
    fig.legend(h1 + h2, l1 + l2, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    return fig


def _error_figure(rec, trajectories: dict, chosen: list[str], title: str, with_tracks: bool) -> bytes:
    """Error over the distance travelled of ``chosen`` (and with ``with_tracks`` their trajectories
    beside the ground truth), each line its own colour x dash, the legend outside the data."""
    truth = rec.ground_truth.score_xy_n_m
    dist = travelled_m(truth)
    span = max(np.ptp(truth, axis=0).max(), 1e-3)
    centre = truth.mean(axis=0)
    fig, axes = plt.subplots(1, 2 if with_tracks else 1, figsize=(13 if with_tracks else 9, 5.6), squeeze=False)
    ax_err = axes[0, -1]
    left_off = []
    for i, m in enumerate(chosen):
        colour, dash = _style(i)
        xy = trajectories[(rec.name, m)].xy_n_m
        ax_err.semilogy(
            dist, np.maximum(np.linalg.norm(xy - truth, axis=1), ERROR_FLOOR_M), color=colour, ls=dash, lw=1.1, label=m
        )
        if with_tracks:
            if np.abs(xy - centre).max() > OVERLAY_LIMIT_FACTOR * span:
                left_off.append(m)
            else:
                axes[0, 0].plot(xy[:, 0], xy[:, 1], color=colour, ls=dash, lw=1.1)
                axes[0, 0].plot(*xy[-1], marker="x", color=colour, ms=7, ls="none")
    if with_tracks:
        off = f"\n(off the chart: {', '.join(left_off)})" if left_off else ""
        _truth_track(axes[0, 0], truth, f"{rec.name}: {title}{off}")
    ax_err.set(
        title="horizontal error over the distance travelled" if with_tracks else f"{rec.name}: {title}",
        xlabel="distance travelled [m]",
        ylabel="error [m]",
    )
    handles, labels = ax_err.get_legend_handles_labels()
    if with_tracks:
        h, lab = axes[0, 0].get_legend_handles_labels()
        handles, labels = h + handles, lab + labels
    fig.legend(handles, labels, loc="lower center", ncol=5, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.06 + 0.035 * ((len(labels) + 4) // 5), 1, 1))
    return _png(fig)


def recording_figures(
    rec, trajectories: dict, table: pd.DataFrame, methods: list[str], outages=None, calibration=None
) -> dict[str, bytes]:
    """One recording's figures as PNG bytes by file name (a unit of work: drawn in any worker,
    written by the caller): ``<rec>.png`` the headline (:func:`headline_methods`),
    ``<rec>_ablations.png`` the graph against its ablations, ``<rec>_others.png`` every other
    method, ``<rec>_envelope.png`` the error of each method that reports a covariance against its
    3-sigma envelope (``outages``: (n, 2) intervals [s], shaded), ``<rec>_calibration.png`` how
    the online calibration converged (``calibration``: ``calibration.csv``'s rows of the recording)."""
    done = [m for m in methods if (rec.name, m) in trajectories]
    out = {f"{rec.name}.png": _png(headline_figure(rec, trajectories, table, methods))}
    shown = set(headline_methods(rec.name, trajectories, table, methods).values())
    ablations = [m for m in done if m in ABLATIONS]
    if ablations:
        base = [m for m in ("graph_batch",) if m in done]
        out[f"{rec.name}_ablations.png"] = _error_figure(
            rec, trajectories, base + ablations, "the graph and its ablations", False
        )
    others = [m for m in done if m not in shown and m not in ablations]
    if others:
        out[f"{rec.name}_others.png"] = _error_figure(rec, trajectories, others, "the other methods", True)
    envelope = _envelope_figure(rec, trajectories, methods, outages)
    if envelope is not None:
        out[f"{rec.name}_envelope.png"] = envelope
    converged = None if calibration is None else _calibration_figure(rec.name, calibration)
    if converged is not None:
        out[f"{rec.name}_calibration.png"] = converged
    return out


def write_figures(
    folder: Path,
    recs,
    trajectories: dict,
    table: pd.DataFrame,
    methods: list[str],
    outages: dict | None = None,
    executor=None,
    calibration: pd.DataFrame | None = None,
) -> tuple[list[str], list[str]]:
    """Every recording's figures (:func:`recording_figures`, drawn by ``executor``'s workers;
    default in this process) and the PRMSE bars. ``outages``: recording -> (n, 2) outage
    intervals [s]; ``calibration``: ``calibration.csv``'s rows. Returns the file names written, and one line per recording whose figures could
    not be drawn (the other outputs do not depend on them)."""
    from wmigraph.execution import InProcess, Unit, run_units

    folder.mkdir(parents=True, exist_ok=True)
    outages = outages or {}
    units = [
        Unit(
            rec.name,
            recording_figures,
            (
                rec,
                {k: v for k, v in trajectories.items() if k[0] == rec.name},
                table[table.recording == rec.name],
                methods,
                outages.get(rec.name),
                None if calibration is None else calibration[calibration.recording == rec.name],
            ),
        )
        for rec in recs
    ]
    problems, written = [], []
    for o in run_units(executor or InProcess(), units, "figures", progress=False):
        if not o.ok:
            problems.append(f"{o.key}: figures not drawn: {o.error}")
            continue
        for name, png in o.value.items():
            (folder / name).write_bytes(png)
            written.append(name)
    mean = table.groupby("method", sort=False).prmse_m.mean().reindex(methods)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.bar(mean.index, mean.values)
    ax.set_yscale("log")
    ax.set(title="PRMSE per method (mean over recordings)", ylabel="PRMSE [m]")
    plt.setp(ax.get_xticklabels(), rotation=30, ha="right")
    fig.tight_layout()
    (folder / "prmse_by_method.png").write_bytes(_png(fig))
    return written + ["prmse_by_method.png"], problems
