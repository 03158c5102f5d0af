"""Running a suite written in a test: the TOML text to a file, a serial run without report."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from slamcmp.runner import run_suite


def run_suite_text(base: Path, text: str, name: str = "suite", **options: Any) -> Path:
    """Write ``text`` to ``base/<name>.toml``, run it into ``base/run`` (serially and without
    the report unless ``options`` say otherwise: they go to run_suite) and return the run
    directory; the suite file is its sibling."""
    suite = Path(base) / f"{name}.toml"
    suite.write_text(text)
    out = Path(base) / "run"
    kw: dict[str, Any] = {"executor": "serial", "report": False, "progress": "none"}
    kw.update(options)
    run_suite(suite, out=out, **kw)
    return out
