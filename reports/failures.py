"""Report sections on what went wrong: failed trials (trial files and failures.csv) and the
last ``slamcmp check`` (check.json), failures first."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from slamcmp import store
from slamcmp.reports.text import fmt


def failed_trials(run_dir: Path, trials: list[store.TrialRecord]) -> list[dict[str, str]]:
    """Failed trials by id: stored runs whose estimator failed, then the rows of failures.csv
    that no trial file explains (crashed trials)."""
    out: dict[str, dict[str, str]] = {}
    for tr in trials:
        if not tr.ok:
            out[tr.id] = {"id": tr.id, "scenario": tr.scenario, "estimator": tr.estimator,
                          "seed": str(tr.seed), "message": str(tr.meta.get("message", ""))}
    p = run_dir / "failures.csv"
    if p.exists():
        try:
            df = pd.read_csv(p, dtype=str, keep_default_na=False)
        except (pd.errors.ParserError, pd.errors.EmptyDataError):
            df = pd.DataFrame()
        for r in df.to_dict("records"):
            tid = r.get("id") or r.get("trial") or ""
            if tid and tid not in out:
                out[tid] = {"id": tid, "scenario": r.get("scenario", ""),
                            "estimator": r.get("estimator", ""), "seed": r.get("seed", ""),
                            "message": r.get("message", "")}
    return [out[k] for k in sorted(out)]


def diverged_trials(trials: list[store.TrialRecord]) -> list[dict[str, str]]:
    """Trials that finished on data without ground truth but failed its health check
    (slamcmp.metrics.health), by id, with the reasons."""
    return [{"id": tr.id, "scenario": tr.scenario, "estimator": tr.estimator,
             "seed": str(tr.seed), "message": "; ".join(tr.meta.get("health_reasons") or [])}
            for tr in sorted(trials, key=lambda t: t.id) if tr.ok and tr.diverged]


_STATUS_ORDER = {"fail": 0, "missing": 1, "warn": 2, "pass": 3}


def check_section(run_dir: Path) -> dict[str, Any] | None:
    """The thresholds section from check.json (None when ``slamcmp check`` never ran)."""
    p = run_dir / "check.json"
    if not p.exists():
        return None
    c = store.read_json(p)
    results = sorted(c.get("results") or [], key=lambda r: (
        _STATUS_ORDER.get(str(r.get("status")), 4),
        str(r.get("scenario")), str(r.get("estimator")), str(r.get("metric")),
        str(r.get("phase"))))
    counts: dict[str, int] = {}
    for r in results:
        counts[str(r.get("status"))] = counts.get(str(r.get("status")), 0) + 1
    return {
        "passed": bool(c.get("passed")),
        "failure_rate": c.get("failure_rate"),
        "counts": sorted(counts.items()),
        "results": [{**r, "value_s": fmt(r.get("value")), "fail_s": fmt(r.get("fail")),
                     "warn_s": fmt(r.get("warn"))} for r in results],
    }
