"""Exercise graders: ``check_<name>(fn)`` tests a learner's function against the reference and prints a verdict.

Each topic keeps its graders in its own file here (``foundations.py``, ``calibration.py``, ...); every public
``check_*`` is re-exported so notebooks call ``helpers.exercises.check_<name>(fn)``. A grader returns
True/False and never raises on a wrong answer.
"""

import importlib
import pkgutil

from ._common import run_check

__all__ = ["run_check"]

for _info in pkgutil.iter_modules(__path__):
    if _info.name.startswith("_"):
        continue
    _mod = importlib.import_module(f"{__name__}.{_info.name}")
    for _name in getattr(_mod, "__all__", []):
        globals()[_name] = getattr(_mod, _name)
        __all__.append(_name)
