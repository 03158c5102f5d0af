"""Shared fixtures: small suites and one run of the packaged `quick` suite per session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "test-artifacts"

TINY_SUITE = """
summary = "tiny: a short loop, two estimators, three seeds (tests)"
root_seed = 7
seeds = 3

[[scenario]]
name = "tiny-loop"
source = "loop"
overrides = { steps = 160, "landmarks.count" = 24 }

[[estimator]]
name = "ekf"

[[estimator]]
name = "isam2"
"""


@pytest.fixture(scope="session")
def tiny_suite(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("suites") / "tiny.toml"
    path.write_text(TINY_SUITE)
    return path


@pytest.fixture(scope="session")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The packaged default suite, run once (all cores), without its report: a test that reads
    the report builds it (`slamcmp report`), after the check it shows."""
    from slamcmp import runner

    out = tmp_path_factory.mktemp("runs") / "quick"
    runner.run_suite("quick", jobs=os.cpu_count() or 1, out=out, report=False, progress="none")
    return out


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS
