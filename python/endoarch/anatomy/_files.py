"""Checks shared by the anatomy's file readers and writers: the file name's suffix, that the
file exists, the unit scale, non-finite points, and a failure of a third-party reader turned
into a ValueError that names the file."""

from __future__ import annotations

import numbers
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Sequence

import numpy as np


def check_suffix(path, allowed: Sequence[str], what: str) -> str:
    suffix = Path(path).suffix.lower()
    if suffix not in allowed:
        raise ValueError(f"{what} file must end in one of {', '.join(allowed)}, got {path}")
    return suffix


def input_file(path, allowed: Sequence[str], what: str) -> tuple[Path, str]:
    suffix = check_suffix(path, allowed, what)
    path = Path(os.fspath(path))
    if not path.is_file():
        raise FileNotFoundError(f"{what} file not found (or not a file): {path}")
    return path, suffix


def check_scale(scale) -> float:
    if isinstance(scale, bool) or not isinstance(scale, numbers.Real) or not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive finite number, got {scale!r}")
    return float(scale)


@contextmanager
def reading(path: Path, what: str):
    """Any failure of a third-party reader (or of the file's content) becomes a ValueError
    that names the file."""
    try:
        yield
    except MemoryError:
        raise
    except Exception as e:
        if isinstance(e, ValueError) and str(path) in str(e):
            raise
        raise ValueError(f"{path}: cannot read this {what} file ({type(e).__name__}: {e})") from e


def check_points(path: Path, points: np.ndarray, what: str) -> None:
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if len(bad):
        raise ValueError(f"{path}: {len(bad)} {what} with non-finite coordinates (NaN or inf), first: {bad[0]}")
