"""Lines of the helpers package: every module, each folder, the paper's path and the whole.

Run: ``python bench/sizes.py [--modules]``.

The paper's path is what notebooks 01-06 teach of the paper's method: the modules listed in ``PAPER_MODULES``
plus the ``core`` modules they import (followed through core's own imports). It leaves out each stage's
``__init__`` (re-exports) and ``cli`` (the command line), the modules that go beyond the paper, the twin, the
demo, the exercises and viz. Physical lines, docstrings and blank lines included, as ``wc -l`` counts them.
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

HELPERS = Path(__file__).resolve().parent.parent / "helpers"
#: The paper's method in each stage folder.
PAPER_MODULES = {
    "calibration": ("board", "intrinsics", "markers"),
    "labeling": ("triangulation", "labels"),
    "compositing": ("cutouts", "backgrounds", "compositor"),
    "networks": ("detector", "hourglass", "data", "training", "checkpoint", "predict"),
    "pose": ("keypoint_pose", "metrics"),
}
#: The issue's targets, lines.
TARGETS = {"paper path": 4000, "package": 12800, "module": 600}


def lines(path: Path) -> int:
    return len(path.read_text().splitlines())


def core_imports(path: Path) -> set[str]:
    """Names of the ``helpers.core`` modules that ``path`` imports."""
    package = path.relative_to(HELPERS).parts[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.ImportFrom):
            continue
        base = list(package[: len(package) - node.level + 1]) if node.level else []
        parts = base + (node.module.split(".") if node.module else [])
        if node.level == 0 and parts[:1] == ["helpers"]:
            parts = parts[1:]
        if parts[:1] != ["core"]:
            continue
        if len(parts) > 1:
            out.add(parts[1])
        else:  # from ..core import io, geometry
            out.update(a.name for a in node.names if (HELPERS / "core" / f"{a.name}.py").exists())
    return out


def paper_path() -> list[Path]:
    files = [HELPERS / stage / f"{m}.py" for stage, mods in PAPER_MODULES.items() for m in mods]
    todo, core = list(files), set()
    while todo:
        for name in core_imports(todo.pop()):
            if name not in core:
                core.add(name)
                todo.append(HELPERS / "core" / f"{name}.py")
    return files + [HELPERS / "core" / f"{c}.py" for c in sorted(core)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--modules", action="store_true", help="print every module's size")
    a = ap.parse_args(argv)
    modules = sorted(HELPERS.rglob("*.py"))
    sizes = {p: lines(p) for p in modules}
    if a.modules:
        for p, n in sorted(sizes.items(), key=lambda kv: -kv[1]):
            print(f"{n:6d}  {p.relative_to(HELPERS)}")
    folders: dict[str, int] = {}
    for p, n in sizes.items():
        rel = p.relative_to(HELPERS)
        key = rel.parts[0] if len(rel.parts) > 1 else rel.name
        folders[key] = folders.get(key, 0) + n
    print("\nfolder                 lines")
    for key, n in sorted(folders.items(), key=lambda kv: -kv[1]):
        print(f"{key:20s} {n:7d}")
    path = paper_path()
    print("\nthe paper's path")
    for p in path:
        print(f"{sizes[p]:6d}  {p.relative_to(HELPERS)}")
    total_path, total = sum(sizes[p] for p in path), sum(sizes.values())
    largest = max(sizes, key=sizes.get)
    goal = TARGETS["paper path"]
    print(f"\npaper path {total_path} lines (target <= {goal}: ratio {total_path / goal:.2f})")
    print(f"package    {total} lines (target < {TARGETS['package']}: ratio {total / TARGETS['package']:.2f})")
    print(f"largest    {sizes[largest]} lines, {largest.relative_to(HELPERS)} (limit {TARGETS['module']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
