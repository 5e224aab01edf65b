"""Workbook-wide settings: quick mode and where the sample data lives.

Quick mode (environment ``WORKBOOK_QUICK=1``, set by ``make test`` and CI) shrinks work so every notebook runs
in seconds; it never skips a stage. Write sizes as ``n_epochs = 2 if QUICK else 30``.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["QUICK", "REPO_ROOT", "DATA_SAMPLES", "GENERATED", "RESULTS", "SHARED_DATA"]

#: WORKBOOK_QUICK set to 1/true/yes/on.
QUICK: bool = os.environ.get("WORKBOOK_QUICK", "0").strip().lower() in ("1", "true", "yes", "on")

REPO_ROOT: Path = Path(__file__).resolve().parents[2]
#: Small committed inputs (models, click files, checkpoints).
DATA_SAMPLES: Path = Path(os.environ.get("WORKBOOK_DATA_SAMPLES", REPO_ROOT / "data_samples"))
#: Rendered sample videos (git-ignored), made by ``make samples``; quick and full renders live side by side.
GENERATED: Path = DATA_SAMPLES / "generated" / ("quick" if QUICK else "full")
#: Where the demo and notebooks write their outputs.
RESULTS: Path = Path(os.environ.get("WORKBOOK_RESULTS", REPO_ROOT / "results"))
#: Real data with published answers, kept outside the repository (may be absent).
SHARED_DATA: Path = Path(os.environ.get("WORKBOOK_SHARED_DATA", REPO_ROOT.parent / "shared" / "data"))
