"""Where a benchmark ran: the commit, the machine and the time, saved beside its figures.

    from provenance import provenance, write_result
    write_result("geometry_timing", figures)   # -> bench/results/geometry_timing.json
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=RESULTS.parent, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance() -> dict:
    """Commit (with a '-dirty' mark for uncommitted changes), CPU, cores, memory, Python, UTC time."""
    commit = _git("rev-parse", "--short=12", "HEAD")
    if commit and _git("status", "--porcelain", "--untracked-files=no"):
        commit += "-dirty"
    try:
        mem_gb = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    except (ValueError, OSError):
        mem_gb = None
    return {"commit": commit or "unknown", "cpu": _cpu_model(), "cores": os.cpu_count(), "memory_gb": mem_gb,
            "python": platform.python_version(),
            "utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")}


def write_result(name: str, figures: dict, path: str | os.PathLike | None = None) -> Path:
    """Writes {"provenance": ..., **figures} to bench/results/<name>.json (or `path`)."""
    out = Path(path) if path else RESULTS / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"provenance": provenance(), **figures}, indent=2) + "\n")
    return out
