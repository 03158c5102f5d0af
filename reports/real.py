"""Report section for recorded data (a trial's scenario_source_kind is not "simulated", or
it has no ground truth): every estimator's map on one axes and the scenario's metrics as a
metric x estimator table."""

from __future__ import annotations

from typing import Any

import pandas as pd

from slamcmp.metrics.summary import representative_value, select
from slamcmp.reports.data import RunData, Scenario
from slamcmp.reports.layout import FigureSink
from slamcmp.reports.maps import overlay_figure
from slamcmp.reports.text import DASH, fmt


def real_section(data: RunData, sink: FigureSink, sc: Scenario) -> dict[str, Any] | None:
    """{"figure": maps over each other (or None), "table": metric table}; None for
    simulated data."""
    if not sc.recorded:
        return None
    fig = overlay_figure(sink, sc)
    m = data.metrics[data.metrics["scenario"].astype(str) == sc.name]
    return {"figure": fig, "table": metric_table(m, sc.estimators)}


def metric_table(m: pd.DataFrame, ests: list[str]) -> dict[str, Any]:
    """Metrics of one scenario as metric x estimator: each cell the representative value
    (:func:`slamcmp.metrics.summary.representative_value`, finite values only), DASH when
    the estimator has none."""
    if m.empty:
        return {"estimators": ests, "rows": []}
    keys = sorted({(str(r.metric), str(r.phase), str(r.unit) if pd.notna(r.unit) else "")
                   for r in m.itertuples()})
    rows = []
    for metric, phase, unit in keys:
        cells = []
        for e in ests:
            v = representative_value(select(m, estimator=e, metric=metric, phase=phase),
                                     skip_nan=True)
            cells.append(DASH if v is None else fmt(v))
        rows.append({"metric": metric, "phase": phase, "unit": unit, "cells": cells})
    return {"estimators": ests, "rows": rows}
