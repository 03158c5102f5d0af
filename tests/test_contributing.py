"""docs/contributing.md's estimator example runs through the runner as written there."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

from slamcmp import runner, store
from slamcmp.estimators import registry

DOC = Path(__file__).resolve().parents[1] / "docs" / "contributing.md"


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)


def test_the_documented_estimator_runs_beside_the_ekf(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (code,) = _blocks("python")
    (suite_text,) = _blocks("toml")
    (tmp_path / "my_estimators.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    suite = tmp_path / "mine.toml"
    suite.write_text(suite_text.replace('source = "loop"',
                                        'source = "loop"\noverrides = { steps = 80 }'))
    try:
        r = runner.run_suite(suite, executor="serial", out=tmp_path / "run", report=False,
                             progress="none")
    finally:
        registry.unregister("dead-reckoning")
        sys.modules.pop("my_estimators", None)
    assert r.n_trials == 6 and r.n_failed == 0
    m = store.load_metrics(tmp_path / "run")
    ate = m[(m.metric == "ate_trans_rmse_m") & (m.phase == "final") & (m.seed != "all")]
    dr = ate[ate.estimator == "dead-reckoning"].value.to_numpy()
    ekf = ate[ate.estimator == "ekf"].value.to_numpy()
    assert np.isfinite(dr).all() and (ekf < dr).all()  # landmarks help
    anees = m[(m.metric == "anees_pose_mean") & (m.seed == "all") & (m.phase == "online")]
    # honest dead reckoning is consistent: mean ANEES of 3 runs near 3 dof
    assert 1.0 < anees[anees.estimator == "dead-reckoning"].value.item() < 6.0


def test_the_suite_format_page_names_every_key() -> None:
    """docs/suite-format.md documents every key a suite file may have."""
    import dataclasses

    from slamcmp import config
    from slamcmp.metrics.evaluate import MetricOptions

    text = (DOC.parent / "suite-format.md").read_text()
    keys = (config._SUITE_KEYS - {"scenario", "sweep", "estimator", "metrics"}
            | config._SCENARIO_KEYS | config._SWEEP_KEYS | config._ESTIMATOR_KEYS
            | {f.name for f in dataclasses.fields(MetricOptions)})
    missing = sorted(k for k in keys if f"| `{k}` |" not in text)
    assert not missing, missing
    for table in ("[[scenario]]", "[[sweep]]", "[[estimator]]", "[metrics]"):
        assert f"## `{table}`" in text
