"""Lines of the helpers package: every module, each folder, the paper's path and the whole.

Run: ``python bench/sizes.py [--modules]``.

The paper's path is what notebooks 01-06 teach of the paper's method: the modules listed in ``PAPER_MODULES``
plus every helpers module they import, followed through the imports of those (inside the stage and in ``core``),
so it counts what a reader of the paper's method must read. A stage whose paper modules import its extras
grows the path by those extras; ``extra_imports`` lists such imports (``tests/test_layout.py`` refuses them).
It leaves out each stage's ``__init__`` (re-exports) and ``cli`` (the command line), the modules that go beyond
the paper and that no paper module imports, the twin, the demo, the exercises and viz. Physical lines,
docstrings and blank lines included, as ``wc -l`` counts them.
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
TARGETS = {"paper path": 4500, "package": 12800, "module": 600}


def lines(path: Path) -> int:
    return len(path.read_text().splitlines())


def helpers_imports(path: Path) -> set[Path]:
    """The helpers modules (files) that ``path`` imports, at the top or inside functions; a package's
    ``__init__`` stands for the package."""
    package = path.relative_to(HELPERS).parts[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.ImportFrom):
            continue
        base = list(package[: len(package) - node.level + 1]) if node.level else []
        parts = base + (node.module.split(".") if node.module else [])
        if node.level == 0:
            if parts[:1] != ["helpers"]:
                continue
            parts = parts[1:]
        target = HELPERS.joinpath(*parts)
        if target.with_suffix(".py").is_file():
            out.add(target.with_suffix(".py"))
            continue
        for a in node.names:  # from ..core import io, geometry / from . import zoom
            if (target / f"{a.name}.py").is_file():
                out.add(target / f"{a.name}.py")
            elif (target / "__init__.py").is_file():
                out.add(target / "__init__.py")
    return out


def paper_modules() -> list[Path]:
    return [HELPERS / stage / f"{m}.py" for stage, mods in PAPER_MODULES.items() for m in mods]


def extra_imports() -> list[tuple[Path, Path]]:
    """(paper module, module) for every import of a stage's own module that is not one of its paper modules."""
    paper = set(paper_modules())
    return [(p, q) for p in paper_modules() for q in sorted(helpers_imports(p))
            if q.parent == p.parent and q not in paper]


def paper_path() -> list[Path]:
    """The paper modules and every helpers module reachable from them through imports (core and stage-internal)."""
    files = paper_modules()
    todo, seen = list(files), set(files)
    while todo:
        for q in helpers_imports(todo.pop()):
            if q not in seen and q.name != "__init__.py":
                seen.add(q)
                todo.append(q)
    return files + sorted(seen - set(files))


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
    for paper, extra in extra_imports():
        print(f"paper module {paper.relative_to(HELPERS)} imports the extra {extra.relative_to(HELPERS)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
