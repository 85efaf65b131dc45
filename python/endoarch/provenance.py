"""Where a result was made: the code's commit, the machine and the time.

Training runs put this in ``summary.json`` and the benches beside their figures, so that every
committed number says what produced it. The commit is read from the git checkout that holds the
imported package (a source tree on ``PYTHONPATH`` or an editable install); an installed copy has
none, and then the version is what identifies the code.
"""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent


def _git(cwd: Path, *args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True,
                              timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def git_commit(where: str | os.PathLike | None = None) -> str:
    """The short commit of the checkout holding `where` (default: this package), with '-dirty'
    for uncommitted changes to tracked files; '' outside a checkout."""
    cwd = Path(where) if where is not None else PACKAGE_DIR
    commit = _git(cwd, "rev-parse", "--short=12", "HEAD")
    if commit and _git(cwd, "status", "--porcelain", "--untracked-files=no"):
        commit += "-dirty"
    return commit


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance(where: str | os.PathLike | None = None) -> dict:
    """Commit, package version, CPU, cores, memory, Python and UTC time."""
    from endoarch import __version__
    try:
        mem_gb = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    except (ValueError, OSError):
        mem_gb = None
    return {"commit": git_commit(where) or "unknown", "endoarch": __version__, "cpu": cpu_model(),
            "cores": os.cpu_count(), "memory_gb": mem_gb, "python": platform.python_version(),
            "utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")}
