"""Handlers of ``slamcmp dataset import | export`` (called by slamcmp.cli).

Each takes the argparse Namespace, prints one result line and returns 0; errors are raised as
InputError / UsageError for the CLI to print in one line.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from slamcmp import UsageError
from slamcmp.datasets.types import Scenario

IMPORT_FORMATS = ("g2o", "gtsam", "mrclam", "victoria")
EXPORT_FORMATS = {"g2o": ".g2o", "gtsam": ".txt"}


def import_scenario(fmt: str, path: str | Path) -> Scenario:
    """Read ``path`` in format ``fmt`` (g2o | gtsam | mrclam | victoria; victoria accepts
    'builtin' for the copy in the gtsam wheel) with each reader's defaults."""
    if fmt == "g2o":
        from slamcmp.datasets.formats.g2o import read_g2o

        return read_g2o(path)
    if fmt == "gtsam":
        from slamcmp.datasets.formats.gtsam_text import read_gtsam_text

        return read_gtsam_text(path)
    if fmt == "mrclam":
        from slamcmp.datasets.formats.mrclam import load_mrclam

        return load_mrclam(path)
    if fmt == "victoria":
        from slamcmp.datasets.formats.victoria import load_victoria

        return load_victoria(path)
    raise UsageError(f"unknown import format {fmt!r} (one of {', '.join(IMPORT_FORMATS)})")


def export_scenario(scenario: Scenario, fmt: str, out: str | Path) -> Path:
    """Write ``scenario`` as ``fmt`` (g2o | gtsam) to ``out``; returns the path."""
    if fmt == "g2o":
        from slamcmp.datasets.formats.g2o import write_g2o

        return write_g2o(scenario, out)
    if fmt == "gtsam":
        from slamcmp.datasets.formats.gtsam_text import write_gtsam_text

        return write_gtsam_text(scenario, out)
    raise UsageError(f"unknown export format {fmt!r} (one of {', '.join(EXPORT_FORMATS)})")


def _mrclam_summary(m) -> list[str]:
    """What an MRCLAM import kept, merged, dropped and fitted: one line each."""
    c, f = m.counts, m.fit
    return [
        f"kept: {c['observations']} landmark observations of {c['measurement_rows']} "
        f"measurement rows, {c['poses']} poses",
        f"merged: {c['merged_repeated_odometry_rows']} odometry and "
        f"{c['merged_repeated_groundtruth_rows']} ground-truth rows with a repeated time "
        "(the last of each kept)",
        f"dropped: {c['dropped_robot_rows']} sightings of other robots, "
        f"{c['dropped_unknown_barcode_rows']} unknown barcodes, "
        f"{c['dropped_outside_span_rows']} outside the time span, "
        f"{c['dropped_at_pose0_rows']} at pose 0",
        f"fitted on {f['fit_poses']} poses / {f['fit_observations']} observations: range bias "
        f"{f['range_bias_removed_m']:+.3f} m (removed), sigma_range {f['sigma_range']:.3f} m, "
        f"sigma_bearing {f['sigma_bearing']:.4f} rad, odometry delay "
        f"{f['odometry_delay_s']:.2f} s, {100 * f['observation_outlier_fraction_3sigma']:.1f} % "
        "of residuals beyond 3 sigma",
    ]


def cmd_import(args: argparse.Namespace) -> int:
    """``slamcmp dataset import FORMAT PATH --out DIR [--force]`` -> a native dataset folder."""
    from slamcmp.datasets.io import save_scenario

    lines: list[str] = []
    mrclam_opts = {k: getattr(args, k, None) for k in ("robot", "fit_fraction")}
    keep_bias = bool(getattr(args, "keep_range_bias", False))
    if args.format != "mrclam" and (any(v is not None for v in mrclam_opts.values())
                                    or keep_bias):
        raise UsageError("--robot, --fit-fraction and --keep-range-bias are options of "
                         "the mrclam import")
    if args.format == "mrclam":
        from slamcmp.datasets.formats.mrclam import read_mrclam

        kw = {k: v for k, v in mrclam_opts.items() if v is not None}
        m = read_mrclam(args.path, remove_range_bias=not keep_bias, **kw)
        s, lines = m.scenario, _mrclam_summary(m)
    else:
        s = import_scenario(args.format, args.path)
    out = save_scenario(s, args.out, force=args.force)
    for line in lines:
        print(line)
    truth = "with ground truth" if s.poses_true is not None else "no ground truth"
    print(f"wrote {out}: {s.name} from {args.format}, {s.n_steps} steps, "
          f"{len(s.landmark_ids)} landmarks, {len(s.observations)} observations, {truth}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """``slamcmp dataset export DIR --format g2o|gtsam [--out FILE]`` (default DIR/<name>.<ext>)."""
    from slamcmp.datasets.io import load_scenario

    if args.format not in EXPORT_FORMATS:
        raise UsageError(f"unknown export format {args.format!r}")
    s = load_scenario(args.dir)
    out = Path(args.out) if args.out is not None else (
        Path(args.dir) / f"{s.name}{EXPORT_FORMATS[args.format]}")
    if out.exists() and out.is_dir():
        raise UsageError(f"{out} is a folder; give a file name with --out")
    path = export_scenario(s, args.format, out)
    print(f"wrote {path}: {s.name} as {args.format}, {s.n_steps} steps, "
          f"{len(s.observations)} observations")
    return 0
