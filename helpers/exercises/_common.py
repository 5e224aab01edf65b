"""Shared grading logic for the exercise checks."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np


def run_check(name: str, fn: Callable, reference: Callable, cases: Iterable[tuple], atol: float = 1e-6) -> bool:
    """Call ``fn(*case)`` and ``reference(*case)`` for each case and print one verdict.

    A stub that returns None (``# your code here`` left unfilled) gets a hint rather than a failure trace.
    Returns True when every case matches within ``atol``.
    """
    for i, case in enumerate(cases):
        expected = np.asarray(reference(*case), dtype=np.float64)
        try:
            got = fn(*case)
        except NotImplementedError:
            print(f"[{name}] not attempted yet: fill in the function and run this cell again.")
            return False
        except Exception as e:  # the learner's code may fail in any way; report it, don't crash the notebook
            print(f"[{name}] case {i}: your function raised {type(e).__name__}: {e}")
            return False
        if got is None:
            print(f"[{name}] not attempted yet: your function returned None.")
            return False
        got = np.asarray(got, dtype=np.float64)
        if got.shape != expected.shape:
            print(f"[{name}] case {i}: expected shape {expected.shape}, got {got.shape}")
            return False
        err = float(np.max(np.abs(got - expected))) if got.size else 0.0
        if not err <= atol:
            print(f"[{name}] case {i}: max |yours - reference| = {err:.3g} > {atol:g}")
            return False
    print(f"[{name}] correct: all cases match the reference.")
    return True
