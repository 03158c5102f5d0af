"""The native dataset format: a folder with a JSON header and CSV tables.

See docs/dataset-format.md for the full description (written for users who write their own).

::

    scenario.json        schema_version, name, seed, dt, source, prior, sensor, odometry_noise,
                         closures, landmark_events, recipe
    odometry.csv         step,dx,dy,dtheta,q_xx,q_xy,q_xt,q_yy,q_yt,q_tt     (steps 1..N)
    observations.csv     step,landmark_id,range,bearing                     (step in 1..N)
    ground_truth.csv     step,x,y,theta              optional               (steps 0..N)
    landmarks.csv        landmark_id,x,y             optional

Floats are written with ``%.17g`` (and JSON floats with ``repr``), so save -> load gives the
same bits back; JSON keys are sorted, so the same scenario always gives the same bytes.
:func:`load_scenario` validates everything and raises InputError naming the file, the line (as
a text editor counts them: the header is line 1) or field, and the value.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from slamcmp import InputError, UsageError
from slamcmp.datasets.header import (
    field_error,
    number,
    odometry_noise_from_dict,
    prior_from_values,
    scenario_header,
    sensor_from_dict,
)
from slamcmp.datasets.types import (
    ClosureEvent,
    FloatArray,
    LandmarkEvent,
    Observations,
    Scenario,
)

SCHEMA_VERSION = 1
HEADER = "scenario.json"
ODOMETRY = "odometry.csv"
OBSERVATIONS = "observations.csv"
GROUND_TRUTH = "ground_truth.csv"
LANDMARKS = "landmarks.csv"

ODOMETRY_COLUMNS = ["step", "dx", "dy", "dtheta", "q_xx", "q_xy", "q_xt", "q_yy", "q_yt", "q_tt"]
OBSERVATION_COLUMNS = ["step", "landmark_id", "range", "bearing"]
GROUND_TRUTH_COLUMNS = ["step", "x", "y", "theta"]
LANDMARK_COLUMNS = ["landmark_id", "x", "y"]
_Q_INDEX = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]


# ----------------------------------------------------------------------------------------
# writing


def _csv(columns: list[str], data: dict[str, np.ndarray]) -> str:
    df = pd.DataFrame({c: data[c] for c in columns}, columns=columns)
    return df.to_csv(index=False, float_format="%.17g", lineterminator="\n")


def header_dict(s: Scenario) -> dict[str, Any]:
    """The scenario.json content of ``s`` (plain JSON types): :func:`scenario_header` with the
    schema version and the prior as one object."""
    h = scenario_header(s)
    mean, cov = h.pop("prior_mean"), h.pop("prior_cov")
    return {"schema_version": SCHEMA_VERSION, **h, "prior": {"mean": mean, "cov": cov}}


def save_scenario(scenario: Scenario, out_dir: str | Path, *, force: bool = False) -> Path:
    """Write ``scenario`` as a dataset folder ``out_dir`` (returned).

    UsageError if ``out_dir`` exists and ``force`` is False. The files are written into a
    temporary sibling folder that is then renamed, so ``out_dir`` is never half written.
    """
    out = Path(out_dir)
    if out.exists() and not force:
        raise UsageError(f"{out} already exists (pass --force to overwrite)")
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out} exists and is not a folder")
    s = scenario
    files: dict[str, str] = {}
    odo = {"step": np.arange(1, s.n_steps + 1), "dx": s.odometry[:, 0], "dy": s.odometry[:, 1],
           "dtheta": s.odometry[:, 2]}
    for name, (i, j) in zip(ODOMETRY_COLUMNS[4:], _Q_INDEX, strict=True):
        odo[name] = s.odometry_cov[:, i, j]
    files[ODOMETRY] = _csv(ODOMETRY_COLUMNS, odo)
    o = s.observations
    files[OBSERVATIONS] = _csv(OBSERVATION_COLUMNS, {"step": o.step, "landmark_id": o.landmark_id,
                                                     "range": o.range, "bearing": o.bearing})
    if s.poses_true is not None:
        P = s.poses_true
        files[GROUND_TRUTH] = _csv(GROUND_TRUTH_COLUMNS, {
            "step": np.arange(P.shape[0]), "x": P[:, 0], "y": P[:, 1], "theta": P[:, 2]})
    if s.landmarks_true is not None:
        files[LANDMARKS] = _csv(LANDMARK_COLUMNS, {
            "landmark_id": s.landmark_ids, "x": s.landmarks_true[:, 0],
            "y": s.landmarks_true[:, 1]})
    header = header_dict(s)
    header["rows"] = {name: text.count("\n") - 1 for name, text in files.items()}
    files = {HEADER: json.dumps(header, indent=2, sort_keys=True, allow_nan=False) + "\n",
             **files}

    parent = out.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = parent / f".{out.name}.tmp-{os.getpid()}"
    old = parent / f".{out.name}.old-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        for name, text in files.items():
            with open(tmp / name, "w", encoding="utf-8", newline="\n") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)
    return out


# ----------------------------------------------------------------------------------------
# reading and validation


class _Table:
    """A CSV file read as text cells, with checked conversion to numbers.

    ``rows``: the row count scenario.json records for the file (written by save_scenario), or
    None (a folder written by hand). When recorded, the count must match and the file must
    end with a newline: a file cut anywhere, at a line end or inside a number, is caught."""

    def __init__(self, path: Path, columns: list[str], rows: int | None = None) -> None:
        self.path = path
        if not path.is_file():
            raise InputError(f"{path}: file not found")
        if rows is not None:
            try:
                with path.open("rb") as f:
                    f.seek(0, os.SEEK_END)
                    size = f.tell()
                    f.seek(max(0, size - 1))
                    last = f.read(1)
            except OSError as exc:
                raise InputError(f"{path}: cannot read: {exc}") from None
            if size and last != b"\n":
                raise InputError(f"{path}: does not end with a newline (truncated file?)")
        try:
            df = pd.read_csv(path, dtype=str, keep_default_na=False, na_filter=False,
                             skipinitialspace=True)
        except pd.errors.EmptyDataError:
            raise InputError(
                f"{path}: empty file (expected the header {','.join(columns)})"
            ) from None
        except (pd.errors.ParserError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: cannot parse CSV: {exc}") from None
        df.columns = [str(c).strip() for c in df.columns]
        missing = [c for c in columns if c not in df.columns]
        if missing:
            raise InputError(
                f"{path}: missing column {missing[0]!r} (header has: {', '.join(df.columns)})"
            )
        self.rows = rows
        self.df = df

    def check_count(self) -> None:
        """The row count against scenario.json's (after the row-by-row checks, which name the
        line of a row deleted in the middle)."""
        if self.rows is not None and len(self.df) != self.rows:
            raise InputError(f"{self.path}: {len(self.df)} rows but {HEADER} says rows = "
                             f"{self.rows} (truncated file?)")

    def __len__(self) -> int:
        return len(self.df)

    def fail(self, row: int, column: str, value: Any, why: str) -> InputError:
        return InputError(f"{self.path} line {row + 2}: {column} {value!r}: {why}")

    def _cells(self, column: str) -> np.ndarray:
        cells = self.df[column].to_numpy(dtype=object)
        for i, c in enumerate(cells):
            if str(c).strip() == "":
                raise self.fail(i, column, "", "missing value (truncated file?)")
        return cells

    def floats(self, column: str) -> FloatArray:
        """The column as float64 (correctly rounded: '%.17g' text gives back the same bits)."""
        cells = self._cells(column)
        try:
            out = np.array(cells, dtype=np.float64)
        except ValueError:
            for i, c in enumerate(cells):
                try:
                    float(c)
                except ValueError:
                    raise self.fail(i, column, c, "not a number") from None
            raise
        bad = np.flatnonzero(~np.isfinite(out))
        if bad.size:
            i = int(bad[0])
            raise self.fail(i, column, cells[i], "not finite")
        return out

    def ints(self, column: str) -> np.ndarray:
        cells = self._cells(column)
        out = np.empty(len(cells), dtype=np.int64)
        for i, c in enumerate(cells):
            try:
                out[i] = int(str(c).strip())
            except ValueError:
                raise self.fail(i, column, c, "not an integer") from None
        return out


def _header(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        h = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read: {exc}") from None
    if not isinstance(h, dict):
        raise InputError(f"{path}: expected a JSON object")
    v = h.get("schema_version")
    if v != SCHEMA_VERSION:
        raise field_error(path, "schema_version", v,
                          f"unknown schema version (this slamcmp reads {SCHEMA_VERSION})")
    return h


def load_scenario(folder: str | Path) -> Scenario:
    """Read and validate a dataset folder (InputError naming file, line or field, and value)."""
    d = Path(folder)
    if not d.is_dir():
        raise InputError(f"{d}: dataset folder not found")
    hp = d / HEADER
    h = _header(hp)
    for key in ("name", "dt", "prior", "sensor"):
        if key not in h:
            raise InputError(f"{hp}: missing field {key}")
    name = h["name"]
    if not isinstance(name, str):
        raise field_error(hp, "name", name, "must be a string")
    dt = number(hp, h, "dt")
    if dt <= 0:
        raise field_error(hp, "dt", dt, "must be positive")
    seed = h.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise field_error(hp, "seed", seed, "must be an integer or null")
    prior = h["prior"]
    if not isinstance(prior, dict) or "mean" not in prior or "cov" not in prior:
        raise InputError(f"{hp}: field prior must have mean and cov")
    mean, cov = prior_from_values(hp, prior["mean"], prior["cov"])
    sensor = sensor_from_dict(hp, h.get("sensor"))
    noise = odometry_noise_from_dict(hp, h.get("odometry_noise"))
    rows = _recorded_rows(hp, h, d)

    # odometry
    t = _Table(d / ODOMETRY, ODOMETRY_COLUMNS, rows.get(ODOMETRY))
    N = len(t)
    if N == 0:
        raise InputError(f"{t.path}: no odometry rows (a scenario needs at least one step)")
    n_decl = h.get("n_steps")
    if n_decl is not None and n_decl != N and ODOMETRY not in rows:  # else: check_count
        raise InputError(
            f"{t.path}: {N} rows but {HEADER} says n_steps = {n_decl!r} (truncated file?)"
        )
    st = t.ints("step")
    expect = np.arange(1, N + 1)
    if not np.array_equal(st, expect):
        i = int(np.flatnonzero(st != expect)[0])
        raise t.fail(i, "step", int(st[i]), f"expected {i + 1} (steps run 1..N in order)")
    t.check_count()
    u = np.column_stack([t.floats(c) for c in ("dx", "dy", "dtheta")])
    Q = np.zeros((N, 3, 3))
    for col, (a, b) in zip(ODOMETRY_COLUMNS[4:], _Q_INDEX, strict=True):
        Q[:, a, b] = t.floats(col)
        Q[:, b, a] = Q[:, a, b]
    for col, a in (("q_xx", 0), ("q_yy", 1), ("q_tt", 2)):
        bad = np.flatnonzero(Q[:, a, a] <= 0)
        if bad.size:
            i = int(bad[0])
            raise t.fail(i, col, float(Q[i, a, a]), "variance must be positive")
    bad = np.flatnonzero(np.linalg.eigvalsh(Q).min(axis=1) <= 0)
    if bad.size:
        i = int(bad[0])
        raise t.fail(i, "q_xx..q_tt", Q[i].tolist(), "covariance is not positive definite")

    # observations
    t = _Table(d / OBSERVATIONS, OBSERVATION_COLUMNS, rows.get(OBSERVATIONS))
    ost = t.ints("step")
    bad = np.flatnonzero((ost < 1) | (ost > N))
    if bad.size:
        i = int(bad[0])
        raise t.fail(i, "step", int(ost[i]), f"no such step (odometry has steps 1..{N})")
    lid = t.ints("landmark_id")
    bad = np.flatnonzero(lid < -1)
    if bad.size:
        i = int(bad[0])
        raise t.fail(i, "landmark_id", int(lid[i]), "must be >= 0, or -1 for a spurious detection")
    rng_ = t.floats("range")
    bad = np.flatnonzero(rng_ <= 0)
    if bad.size:
        i = int(bad[0])
        raise t.fail(i, "range", float(rng_[i]), "must be positive")
    brg = t.floats("bearing")
    bad = np.flatnonzero(np.abs(brg) > math.pi + 1e-9)
    if bad.size:
        i = int(bad[0])
        raise t.fail(i, "bearing", float(brg[i]), "must be in [-pi, pi] (radians)")
    t.check_count()
    order = np.lexsort((brg, rng_, lid, ost))
    same = np.flatnonzero((np.diff(ost[order]) == 0) & (np.diff(lid[order]) == 0)
                          & (np.diff(rng_[order]) == 0) & (np.diff(brg[order]) == 0))
    if same.size:
        i = int(max(order[same[0]], order[same[0] + 1]))
        raise t.fail(i, "row", ",".join(t.df.iloc[i].tolist()),
                     f"duplicate of line {int(min(order[same[0]], order[same[0] + 1])) + 2}")
    order = np.lexsort((lid, ost))  # by step, then landmark id; stable
    obs = Observations(step=ost[order], landmark_id=lid[order], range=rng_[order],
                       bearing=brg[order])

    # optional ground truth and landmarks
    poses = None
    if (d / GROUND_TRUTH).exists():
        t = _Table(d / GROUND_TRUTH, GROUND_TRUTH_COLUMNS, rows.get(GROUND_TRUTH))
        gst = t.ints("step")
        expect = np.arange(0, N + 1)
        if len(t) != N + 1 or not np.array_equal(gst, expect):
            i = int(np.flatnonzero(gst != expect[: len(gst)])[0]) if len(gst) and not \
                np.array_equal(gst, expect[: len(gst)]) else min(len(gst), N)
            got = int(gst[i]) if i < len(gst) else "end of file"
            raise t.fail(i, "step", got, f"expected {i} (ground truth has steps 0..{N})")
        t.check_count()
        poses = np.column_stack([t.floats(c) for c in ("x", "y", "theta")])
    lms = None
    if (d / LANDMARKS).exists():
        t = _Table(d / LANDMARKS, LANDMARK_COLUMNS, rows.get(LANDMARKS))
        ids = t.ints("landmark_id")
        bad = np.flatnonzero(ids < 0)
        if bad.size:
            i = int(bad[0])
            raise t.fail(i, "landmark_id", int(ids[i]), "must be >= 0")
        _, first = np.unique(ids, return_index=True)
        if first.size != ids.size:
            i = int(np.setdiff1d(np.arange(ids.size), first)[0])
            raise t.fail(i, "landmark_id", int(ids[i]), "duplicate landmark id")
        lms = np.column_stack([t.floats("x"), t.floats("y")])
        t.check_count()
        unknown = np.flatnonzero((lid >= 0) & ~np.isin(lid, ids))
        if unknown.size:
            i = int(unknown[0])
            raise InputError(
                f"{d / OBSERVATIONS} line {i + 2}: landmark_id {int(lid[i])}: not in "
                f"{LANDMARKS} ({ids.size} landmarks; truncated file?)")
    else:
        ids = np.unique(obs.landmark_id[obs.landmark_id >= 0]).astype(np.int64)

    closures, events = _events(hp, h, N)
    recipe = h.get("recipe", {})
    if not isinstance(recipe, dict):
        raise field_error(hp, "recipe", recipe, "must be an object")
    source = h.get("source", "file")
    return Scenario(
        name=name, seed=seed, dt=dt, prior_mean=mean, prior_cov=cov, odometry=u,
        odometry_cov=Q, observations=obs, sensor=sensor, odometry_noise=noise,
        poses_true=poses, landmark_ids=ids, landmarks_true=lms, closures=closures,
        landmark_events=events, recipe=recipe, source=str(source),
    )


def _recorded_rows(hp: Path, h: dict, d: Path) -> dict[str, int]:
    """scenario.json's ``rows`` ({file: row count}; {} when absent), checked: known file
    names, non-negative integers, and every file it names present."""
    rows = h.get("rows")
    if rows is None:
        return {}
    if not isinstance(rows, dict):
        raise field_error(hp, "rows", rows, "must be an object {file: row count}")
    known = (ODOMETRY, OBSERVATIONS, GROUND_TRUTH, LANDMARKS)
    for name, n in rows.items():
        if name not in known:
            raise field_error(hp, f"rows.{name}", n, f"unknown file (known: {', '.join(known)})")
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise field_error(hp, f"rows.{name}", n, "must be a non-negative integer")
        if not (d / name).is_file():
            raise InputError(f"{d / name}: file not found ({HEADER} records {n} rows for it; "
                             f"if it was removed on purpose, remove rows.{name} there too)")
    return dict(rows)


def _events(
    hp: Path, h: dict, N: int
) -> tuple[tuple[ClosureEvent, ...], tuple[LandmarkEvent, ...]]:
    closures = []
    for i, c in enumerate(h.get("closures", []) or []):
        key = f"closures[{i}]"
        try:
            ev = ClosureEvent(int(c["step"]), tuple(int(x) for x in c["landmark_ids"]),
                              int(c["gap_steps"]), float(c["gap_path_m"]))
        except (KeyError, TypeError, ValueError):
            raise field_error(
                hp, key, c, "needs step, landmark_ids, gap_steps, gap_path_m") from None
        if not 1 <= ev.step <= N:
            raise field_error(hp, f"{key}.step", ev.step, f"no such step (1..{N})")
        closures.append(ev)
    events = []
    for i, e in enumerate(h.get("landmark_events", []) or []):
        key = f"landmark_events[{i}]"
        try:
            to = e.get("to")
            ev2 = LandmarkEvent(int(e["step"]), int(e["landmark_id"]),
                                None if to is None else (float(to[0]), float(to[1])))
        except (KeyError, TypeError, ValueError, IndexError, AttributeError):
            raise field_error(
                hp, key, e, "needs step, landmark_id and to ([x, y] or null)") from None
        if not 1 <= ev2.step <= N:
            raise field_error(hp, f"{key}.step", ev2.step, f"no such step (1..{N})")
        events.append(ev2)
    return tuple(closures), tuple(events)
