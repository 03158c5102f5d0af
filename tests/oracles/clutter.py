"""What association without ids must achieve under clutter, for filters and smoothers alike."""

from __future__ import annotations

from slamcmp.metrics import trajectory as traj


def assert_clutter_associations(run, scenario) -> None:
    """Final associations of ``run`` on ``scenario`` (ids hidden, clutter present), over every
    observation, clutter included: precision >= 0.98 and recall >= 0.95 (issue 14's bar). A
    clutter detection that started a landmark of its own would count against precision (it
    did, ~0.87 on the loop with one per step, before new landmarks waited for confirmation);
    so would one merged into a mapped landmark. Held first sightings of a landmark that was
    then confirmed carry its label (they count for recall)."""
    ids = scenario.observations.landmark_id
    every = traj.association_scores(run.final_associations, ids)
    assert every.precision >= 0.98 and every.recall >= 0.95, (every.precision, every.recall)
    real = ids >= 0
    fa = run.final_associations
    clutter_labelled = int(((fa >= 0) & ~real).sum())
    assert clutter_labelled <= 0.2 * int((~real).sum()), clutter_labelled
