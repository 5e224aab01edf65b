"""Writing files safely and reading JSON with errors that name the file: what every file format builds on.

Writes are atomic (a temporary file, then a rename) and refuse to replace an existing file unless
``overwrite=True``. Millimetres on disk, metres in memory (``MM_PER_M``).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

MM_PER_M = 1000.0

__all__ = ["MM_PER_M", "atomic_write_bytes", "atomic_write_text", "read_json", "write_json", "require", "numbers",
           "int_id"]

_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write_bytes(path, data: bytes, overwrite: bool = False) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        # mkstemp creates 0600 files; give the result the permissions a plain open() would have.
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path, text: str, overwrite: bool = False) -> Path:
    """Write ``text`` (UTF-8) atomically to ``path``."""
    return atomic_write_bytes(path, text.encode("utf-8"), overwrite)


def read_json(path):
    """Parse a JSON file; a missing file raises FileNotFoundError and bad JSON a ValueError naming the path."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ValueError(f"{path} is not valid JSON: {e}") from e


def write_json(path, obj, overwrite: bool = False, indent: int | None = 1) -> Path:
    """Write ``obj`` as JSON atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=indent) + "\n", overwrite)


def require(d: dict, key: str, path: Path, where: str):
    """``d[key]``, or a ValueError naming the file and the place (``where``, e.g. "frame 3") that lacks it."""
    if not isinstance(d, dict) or key not in d:
        raise ValueError(f"{path}: {where} is missing the key '{key}'")
    return d[key]


def numbers(x, n: int, path: Path, where: str) -> np.ndarray:
    """``x`` as ``n`` finite float64 numbers (n,), or a ValueError naming the file and the place."""
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.size != n:
        raise ValueError(f"{path}: {where} must have {n} numbers; got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{path}: {where} contains NaN or inf")
    return a


def int_id(k, path: Path, what: str = "frame id") -> int:
    """A JSON key (frame id, object id, keypoint index) as an int, or a ValueError naming the file."""
    try:
        return int(k)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: {what} '{k}' is not an integer") from None
