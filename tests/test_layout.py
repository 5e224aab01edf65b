"""The package layout rule, checked from the parsed imports of every module.

A stage folder (``calibration``, ``labeling``, ``compositing``, ``networks``, ``pose``) and the ``twin`` imports
``helpers.core`` and its own folder, never another stage, so ``core/`` plus one stage folder can be copied into
a lab project. ``core`` imports only itself. ``viz``, ``exercises``, ``demo`` and the command line orchestrate
and may import anything.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

HELPERS = Path(__file__).resolve().parent.parent / "helpers"
STAGES = ("calibration", "labeling", "compositing", "networks", "pose", "twin")
MAX_MODULE_LINES = 600


def helpers_imports(path: Path, source: str | None = None) -> list[tuple[int, str]]:
    """(line, top-level helpers folder) for every import of a helpers module in ``path`` (or in ``source``, read
    as if it were that file)."""
    rel = path.relative_to(HELPERS)
    package = ["helpers", *rel.parts[:-1]]
    out = []
    for node in ast.walk(ast.parse(path.read_text() if source is None else source, str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                if len(base) == 0:
                    raise AssertionError(f"{path}:{node.lineno} imports above the package")
                target = ".".join(base + ([node.module] if node.module else []))
                # ``from . import x`` names modules of the package itself
                targets = [target] if node.module else [f"{target}.{a.name}" for a in node.names]
            else:
                targets = [node.module or ""]
        else:
            continue
        for t in targets:
            parts = t.split(".")
            if parts[0] == "helpers":
                out.append((node.lineno, parts[1] if len(parts) > 1 else ""))
    return out


def modules() -> list[Path]:
    return sorted(HELPERS.rglob("*.py"))


@pytest.mark.parametrize("folder", ("core", *STAGES))
def test_a_stage_imports_core_and_itself_only(folder):
    allowed = {"core", folder}
    bad = [f"{p.relative_to(HELPERS)}:{line} imports helpers.{target or '(package root)'}"
           for p in sorted((HELPERS / folder).rglob("*.py")) for line, target in helpers_imports(p)
           if target not in allowed]
    assert not bad, "\n".join(bad)


def test_the_checker_resolves_every_import_form():
    probe = HELPERS / "pose" / "probe.py"
    source = ("from ..networks import training\nfrom . import solvers\nfrom ..core.io import read_json\n"
              "import helpers.labeling\nfrom helpers.core import geometry\nimport numpy\n")
    assert helpers_imports(probe, source) == [(1, "networks"), (2, "pose"), (3, "core"), (4, "labeling"), (5, "core")]


def test_no_module_is_longer_than_the_limit():
    sizes = {str(p.relative_to(HELPERS)): len(p.read_text().splitlines()) for p in modules()}
    long = {name: n for name, n in sizes.items() if n > MAX_MODULE_LINES}
    assert not long, f"modules over {MAX_MODULE_LINES} lines: {long}"


def test_the_package_docstring_states_the_rule():
    import helpers

    doc = helpers.__doc__ or ""
    assert "core" in doc and "never another stage" in doc


def _sizes_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_sizes", HELPERS.parent / "bench" / "sizes.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("stage", ("calibration", "labeling", "compositing", "networks", "pose"))
def test_a_stage_s_paper_modules_import_no_extra(stage):
    # the paper's method alone is reachable: its modules import core and each other, the extras build on them
    sizes = _sizes_module()
    bad = [f"{p.relative_to(HELPERS)} imports {q.relative_to(HELPERS)}" for p, q in sizes.extra_imports()
           if p.parent.name == stage]
    assert not bad, "\n".join(bad)


def test_the_size_checker_follows_imports_inside_a_stage(tmp_path):
    sizes = _sizes_module()
    path = sizes.paper_path()
    assert all(p.exists() for p in path), [str(p) for p in path if not p.exists()]
    assert {p.parent.name for p in path} == {"core", *sizes.PAPER_MODULES}
    assert HELPERS / "core" / "procrustes.py" in path  # pose's keypoint_pose -> core.procrustes (Horn)


def test_the_paper_path_keeps_its_size():
    # counted through the stage-internal imports too (target 4,500); fails a regrowth of the paper's modules
    sizes = _sizes_module()
    total = sum(sizes.lines(p) for p in sizes.paper_path())
    assert total <= 4500, f"the paper's path is {total} lines (bench/sizes.py)"


def test_core_and_pose_copied_into_a_lab_package_give_the_paper_s_pose(tmp_path):
    # the paper's pose (keypoint_pose + metrics and what they import) in <= 1,500 lines, no argparse, no workbook
    # path; run in a fresh interpreter that finds only the copy
    import shutil
    import subprocess
    import sys

    sizes = _sizes_module()
    files, todo = set(), [HELPERS / "pose" / "keypoint_pose.py", HELPERS / "pose" / "metrics.py"]
    while todo:
        p = todo.pop()
        if p not in files:
            files.add(p)
            todo += [q for q in sizes.helpers_imports(p) if q.name != "__init__.py"]
    text = "".join(p.read_text() for p in files)
    assert sum(sizes.lines(p) for p in files) <= 1500, sorted(str(p.relative_to(HELPERS)) for p in files)
    assert "argparse" not in text and "DATA_SAMPLES" not in text and "data_samples" not in text
    lab = tmp_path / "mylab"
    for folder in ("core", "pose"):
        shutil.copytree(HELPERS / folder, lab / folder, ignore=shutil.ignore_patterns("__pycache__"))
    (lab / "__init__.py").write_text("")
    probe = (
        "import sys, numpy as np\n"
        "from mylab.pose.keypoint_pose import pose_horn\n"
        "K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])\n"
        "kp = np.random.default_rng(0).uniform(-0.05, 0.05, (12, 3))\n"
        "P = kp + [0.0, 0.0, 0.6]\n"
        "uv = P[:, :2] / P[:, 2:] * 500.0 + [320, 240]\n"
        "D = np.zeros((480, 640))\n"
        "D[np.round(uv[:, 1]).astype(int), np.round(uv[:, 0]).astype(int)] = P[:, 2]\n"
        "uv = np.round(uv)\n"
        "res = pose_horn(uv, D, K, kp)\n"
        "print(res.ok, 'torch' in sys.modules, 'helpers' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True,
                         env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(tmp_path)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "False", "False"], out.stdout
