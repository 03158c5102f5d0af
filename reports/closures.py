"""Report section: loop closures, the error and the claimed uncertainty just before and
just after each closure (online estimate of the chosen seed)."""

from __future__ import annotations

import numpy as np

from slamcmp.reports import figures as F
from slamcmp.reports.data import Figure, RunData, Scenario, col, has
from slamcmp.reports.layout import FigureSink


def closure_figure(data: RunData, sink: FigureSink, sc: Scenario) -> Figure | None:
    """Before / after pairs at every loop closure of the chosen seed (None without any)."""
    closures = data.closures(sc)
    if not len(closures):
        return None
    names, err_b, err_a, cov_b, cov_a, cols = [], [], [], [], [], []
    for e in sc.estimators:
        df = data.seed_steps(sc, e)
        if df is None or not has(df, "online_pos_err_m"):
            continue
        idx = {int(s): i for i, s in enumerate(df["step"].to_numpy())}
        pairs = [(idx[c - 1], idx[c]) for c in closures if c - 1 in idx and c in idx]
        if not pairs:
            continue
        b, a = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
        pe, ct = col(df, "online_pos_err_m"), col(df, "online_cov_trace_pos_m2")
        names.append(e)
        cols.append(F.estimator_colour(e))
        err_b.append(pe[b])
        err_a.append(pe[a])
        cov_b.append(np.sqrt(ct[b]))
        cov_a.append(np.sqrt(ct[a]))
    if not names:
        return None
    fig = F.new_figure(max(6.4, 1.3 * len(names) * 2 + 1.5), 3.8)
    ax1, ax2 = fig.subplots(1, 2)
    F.plot_before_after_on_axes(ax1, names, err_b, err_a, cols)
    F.plot_before_after_on_axes(ax2, names, cov_b, cov_a, cols)
    ax1.set_ylabel("position error [m]")
    ax2.set_ylabel(r"$\sqrt{\mathrm{tr}\,P_{xy}}$ (claimed position sigma) [m]")
    ax1.set_title("error")
    ax2.set_title("claimed uncertainty")
    return sink.save(fig, f"{sc.slug}_closures.png", "Loop closure: just before vs just after",
                     f"Seed {sc.seed}, online estimate, {len(closures)} closure(s) at step(s) "
                     f"{', '.join(str(c) for c in closures[:10])}"
                     f"{' ...' if len(closures) > 10 else ''}: the value at step k-1 (hollow) "
                     "and at the closure step k (filled).")
