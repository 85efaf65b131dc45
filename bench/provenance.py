"""Where a benchmark ran, saved beside its figures (see endoarch.provenance).

    from provenance import provenance, write_result
    write_result("geometry_timing", figures)   # -> bench/results/geometry_timing.json
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from endoarch.provenance import provenance as _package_provenance

RESULTS = Path(__file__).resolve().parent / "results"


def provenance() -> dict:
    """The provenance of this checkout (the benches time the code beside them)."""
    return _package_provenance(RESULTS.parent)


def write_result(name: str, figures: dict, path: str | os.PathLike | None = None) -> Path:
    """Writes {"provenance": ..., **figures} to bench/results/<name>.json (or `path`)."""
    out = Path(path) if path else RESULTS / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"provenance": provenance(), **figures}, indent=2) + "\n")
    return out
