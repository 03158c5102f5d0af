"""Where a run came from: package versions, git commit, machine, timestamps (for manifests)."""

from __future__ import annotations

import os
import platform
import subprocess
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from slamcmp import __version__

#: Packages whose version a resumed run must share with the run it continues.
RESUME_PACKAGES = ("slamcmp", "gtsam", "numpy", "scipy")


def versions() -> dict[str, str]:
    from importlib import metadata

    out = {"slamcmp": __version__, "python": platform.python_version()}
    for pkg in ("gtsam", "numpy", "scipy", "pandas", "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def git_commit() -> str | None:
    here = Path(__file__).resolve().parent
    for cwd in (Path.cwd(), here):
        try:
            r = subprocess.run(
                ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=5
            )
        except (OSError, subprocess.SubprocessError):
            return None
        if r.returncode == 0:
            return r.stdout.strip()
    return None


def machine() -> dict[str, Any]:
    import psutil

    mem = round(psutil.virtual_memory().total / 2**30, 1)
    return {
        "hostname": platform.node(),
        "platform": platform.platform(),
        "processor": platform.machine(),
        "cpu_count": os.cpu_count(),
        "memory_gib": mem,
    }


def now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def rss_mb() -> float:
    import psutil

    return float(psutil.Process().memory_info().rss) / 2**20


def peak_rss_mb() -> float:
    """High-water mark of this process's resident memory (an upper bound for the trial)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
