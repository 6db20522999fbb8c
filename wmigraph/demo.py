"""``wmigraph demo``: the main job on the built-in simulator.

Today it simulates the paper preset (cached), reads every recording back through the validating
reader, and writes a results folder with the recording table, the ground-truth trajectories and the
configuration. The comparison methods and the smoother join this report as they are built.
"""

from __future__ import annotations

import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import yaml  # noqa: E402

from wmigraph.atomic import atomic_dir  # noqa: E402
from wmigraph.cache import cached_simulation  # noqa: E402
from wmigraph.recording_io import list_recordings, read_recording  # noqa: E402
from wmigraph.summary import summarize  # noqa: E402

PRESET = "paper"


def run_demo(out: str | Path, overwrite: bool = True) -> Path:
    t0 = time.perf_counter()
    data = cached_simulation(PRESET)
    recordings = [read_recording(p) for p in list_recordings(data)]
    import pandas as pd

    table = pd.DataFrame([summarize(r) for r in recordings])
    with atomic_dir(out, overwrite=overwrite) as tmp:
        table.to_csv(tmp / "recordings.csv", index=False, float_format="%.4f")
        (tmp / "figures").mkdir()
        fig, axes = plt.subplots(1, 2, figsize=(12, 5))
        for ax, split in zip(axes, ("train", "test")):
            for r in recordings:
                if r.split == split:
                    ax.plot(r.ground_truth.pos_n_m[:, 0], r.ground_truth.pos_n_m[:, 1], lw=0.8, label=r.name)
            ax.set_title(f"{PRESET} preset, {split} recordings (ground truth)")
            ax.set_xlabel("east [m]")
            ax.set_ylabel("north [m]")
            ax.axis("equal")
        axes[1].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(tmp / "figures" / "trajectories.png", dpi=120)
        plt.close(fig)
        (tmp / "config.yaml").write_text(yaml.safe_dump({"preset": PRESET, "data": str(data)}, sort_keys=False))
    print(table.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    print(f"data: {data}")
    print(f"results: {out} ({time.perf_counter() - t0:.1f} s)")
    return Path(out)
