"""Training curves, beyond the paper: the history rows of :func:`~helpers.networks.training.train_model` as a
``<kind>_curves.csv`` (written during training), read back and plotted (notebook 05)."""

from __future__ import annotations

import csv
import io as stdio
from pathlib import Path

import numpy as np

from ..core import io

__all__ = ["write_curves", "read_curves", "plot_curves"]


def write_curves(path, rows: list[dict]) -> None:
    """Write history rows (dicts of numbers) as a ``<kind>_curves.csv`` (the union of their keys as columns)."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = stdio.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    io.atomic_write_text(Path(path), buf.getvalue(), overwrite=True)


def read_curves(path) -> list[dict]:
    """Rows of a ``<kind>_curves.csv`` as dicts of floats."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in csv.DictReader(f)]


def plot_curves(rows: list[dict], ax=None, metric: str | None = None):
    """Training and validation loss against the step (log scale) and, on a twin axis, the validation metric."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    steps = [r["step"] for r in rows]
    ax.plot(steps, [r["train_loss"] for r in rows], label="train loss")
    if any("val_loss" in r for r in rows):
        ax.plot(steps, [r.get("val_loss", np.nan) for r in rows], label="val loss")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    metric = metric or next((m for m in ("val_pck5", "val_iou80") if any(m in r for r in rows)), None)
    if metric:
        ax2 = ax.twinx()
        ax2.plot(steps, [r.get(metric, np.nan) for r in rows], "k--", label=metric)
        ax2.set_ylim(0, 1.02)
        ax2.set_ylabel(metric)
        ax2.legend(loc="center right")
    ax.legend(loc="upper right")
    return ax
