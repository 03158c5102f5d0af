"""What association without ids must achieve under clutter, for filters and smoothers alike."""

from __future__ import annotations

from slamcmp.metrics import trajectory as traj


def assert_clutter_associations(run, scenario) -> None:
    """Final associations of ``run`` on ``scenario`` (ids hidden, clutter present): precision
    >= 0.98 over the real landmarks' observations, recall >= 0.95 overall, and an overall
    precision below that. Each clutter detection far from every landmark starts a landmark of
    its own (the new-landmark rule), which costs overall precision (~0.87 on the loop with
    one spurious detection per step), not the association of real observations."""
    ids = scenario.observations.landmark_id
    every = traj.association_scores(run.final_associations, ids)
    real = ids >= 0
    r = traj.association_scores(run.final_associations[real], ids[real])
    assert r.precision >= 0.98 and every.recall >= 0.95
    assert every.precision < r.precision
