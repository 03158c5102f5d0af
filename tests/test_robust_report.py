"""The robustness report section (slamcmp.reports.robustness)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from slamcmp.reports.robustness import stress_tables


def _rows():
    rows = []
    ate = {("ekf", 0.5): [0.10, 0.12], ("ekf", 2.0): [0.50, 0.70],
           ("isam2-nn", 0.5): [0.08, 0.08], ("isam2-nn", 2.0): [0.09, 0.09]}
    for (e, lv), vals in ate.items():
        for seed, v in enumerate(vals):
            rows.append({"scenario": f"clutter-{lv:g}", "estimator": e, "seed": str(seed),
                         "metric": "ate_trans_rmse_m", "value": v, "unit": "m",
                         "phase": "final"})
        rows.append({"scenario": f"clutter-{lv:g}", "estimator": e, "seed": "all",
                     "metric": "ate_trans_rmse_m", "value": 99.0, "unit": "m",
                     "phase": "final"})
    rows.append({"scenario": "vanishing", "estimator": "ekf", "seed": "0",
                 "metric": "ate_trans_rmse_m", "value": 1.0, "unit": "m", "phase": "final"})
    return pd.DataFrame(rows)


def test_stress_table_means_and_sentences():
    (t,) = stress_tables(_rows())
    assert t.group == "clutter" and t.levels == (0.5, 2.0)
    assert t.estimators == ("ekf", "isam2-nn")
    np.testing.assert_allclose(t.values["ate_trans_rmse_m"], [[0.11, 0.6], [0.08, 0.09]])
    assert np.isnan(t.values["assoc_precision"]).all()
    assert t.sentences[0] == ("Under clutter at level 2, isam2-nn has the lowest ATE "
                              "(0.09 m).")
    assert "ekf degrades under clutter: ATE 0.11 m at 0.5, 0.6 m at 2 (5.5x)." in t.sentences
    assert t.sentences[-1].endswith(": isam2-nn.")
