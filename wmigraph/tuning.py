"""Settings chosen on training data only: the graph inflation of a network's calibrated variance,
picked by running the graph on the checkpoint's own validation recordings (nested validation: the
network never trained on them, and no test recording is read).

Why an inflation at all: the graph treats every 0.2 s network step as independent, but a network's
errors are correlated from step to step (a per-run wheel radius it cannot see, a slow slip), so its
per-step variance, honest for one step, overstates what N steps together know by up to N times.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from wmigraph.atomic import atomic_file
from wmigraph.calibration import VarianceCalibration, with_graph_inflate
from wmigraph.errors import WmigraphError
from wmigraph.graph.builder import GraphConfig
from wmigraph.graph.methods import batch
from wmigraph.metrics import prmse_m
from wmigraph.predictions import calibration_of
from wmigraph.protocol import Protocol
from wmigraph.training import load_model, validation_recordings

#: Candidate inflations (x the calibrated per-step variance).
GRAPH_INFLATE_CANDIDATES = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0)
#: Candidates whose validation PRMSE is within this fraction of the best are a tie, which the one
#: that trusts the network least wins: a learned factor earns its weight, and a network's errors
#: are correlated over a recording in ways few validation recordings show (on the WID car 08's
#: network, validated on noisy-reference trial 06, scored 2.282 m at x100 and 2.283 at x1000 and
#: without the network, and made trial 08 twice as bad at x100).
TIE_FRACTION = 0.01


def pick_inflation(score: dict) -> float:
    """The inflation of {candidate: mean validation PRMSE [m]} to use: the largest of those within
    ``TIE_FRACTION`` of the lowest."""
    return max(c for c in score if score[c] <= min(score.values()) * (1.0 + TIE_FRACTION))


def choose_graph_inflate(
    path: str | Path, data: str | Path, candidates=GRAPH_INFLATE_CANDIDATES, progress=None
) -> tuple[VarianceCalibration, dict]:
    """Run ``graph_batch`` on the validation recordings of the calibrated checkpoint ``path`` (read
    from its training ``data``) with each candidate inflation, and without the network; store the
    one with the lowest mean PRMSE in the checkpoint (of those within ``TIE_FRACTION`` of it, the
    largest). Returns the calibration and the table
    {candidate or "no_nn": [PRMSE per recording]}."""
    model, ckpt = load_model(path, expected_type="wminet_hi")
    cal = calibration_of(ckpt)
    if cal is None:
        raise WmigraphError(f"{path}: no variance calibration (wmigraph calibrate without --graph first)")
    recs = validation_recordings(ckpt, data, path)
    models = {"wminet_hi": (model, ckpt)}
    table: dict = {}
    for rec in recs:
        proto = Protocol.from_recording(rec)
        truth = rec.ground_truth.score_xy_n_m
        for c in candidates:
            table.setdefault(float(c), []).append(
                prmse_m(
                    truth, batch(rec, proto, models, GraphConfig.for_recording(rec, nn_var_inflate=float(c))).xy_n_m
                )
            )
        table.setdefault("no_nn", []).append(
            prmse_m(truth, batch(rec, proto, models, GraphConfig.for_recording(rec).without("nn")).xy_n_m)
        )
        if progress:
            progress(rec.name, {k: v[-1] for k, v in table.items()})
    best = pick_inflation({float(c): float(np.mean(table[float(c)])) for c in candidates})
    chosen = with_graph_inflate(
        cal,
        best,
        graph_inflate_choice={"recordings": [r.name for r in recs], "prmse_m": {str(k): v for k, v in table.items()}},
    )
    ckpt["calibration"] = chosen.to_dict()
    with atomic_file(Path(path), "wb") as fh:
        torch.save(ckpt, fh)
    return chosen, table
