"""The benchmark runner: plan the trials of a suite, run them in parallel, store, aggregate.

A trial is one (scenario, seed, estimator). Trials go to workers as plain dicts
(:mod:`.trial`); each worker simulates or loads its scenario, builds the estimator inside the
process, runs it, computes the trial's metrics and writes the trial file atomically. The parent
(:mod:`.sweep`) checks everything before any work, schedules (:mod:`.executors`), shows progress
and, at the end, merges the trial files into ``metrics.csv`` with the cross-seed aggregates
(:mod:`.aggregate`) and builds the report. :mod:`.provenance` records versions and machine.
"""

from slamcmp.runner.aggregate import (
    TIMING_UNITS,
    deterministic_metrics,
    finalize,
    no_truth_references,
)
from slamcmp.runner.sweep import (
    RunResult,
    available,
    check_scenarios,
    data_suite,
    plan_trials,
    run_suite,
)
from slamcmp.runner.trial import load_scenario, run_trial

__all__ = [
    "TIMING_UNITS",
    "RunResult",
    "available",
    "check_scenarios",
    "data_suite",
    "deterministic_metrics",
    "finalize",
    "load_scenario",
    "no_truth_references",
    "plan_trials",
    "run_suite",
    "run_trial",
]
