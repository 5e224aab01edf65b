"""Test-wide settings: a headless matplotlib, quick mode, and one thread per BLAS/torch pool.

Pinned threads keep timings and results stable on a 2-core shared machine; notebooks run in their own kernels
and inherit the environment variables set here.
"""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("WORKBOOK_QUICK", "1")
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

try:
    import torch

    torch.set_num_threads(1)
except ImportError:  # torch-free modules are still testable
    pass

try:
    import cv2

    cv2.setNumThreads(1)
except ImportError:
    pass

try:
    from hypothesis import settings

    # Derandomized: a property test explores the same examples on every run, so CI results are reproducible;
    # `pytest --hypothesis-profile=explore` searches fresh examples.
    settings.register_profile("workbook", derandomize=True, deadline=None)
    settings.register_profile("explore", deadline=None)
    settings.load_profile("workbook")
except ImportError:
    pass
