"""Files other tools load: per-frame angles (CSV, OpenSim ``.mot``), strides and cycles (CSV).

Every CSV is plain comma-separated text with ONE header row of column names
on the first line and no comment lines, so that
``numpy.genfromtxt(path, delimiter=",", names=True)``, ``pandas.read_csv`` and
spreadsheets read it as is. Missing values are written as ``nan``.

* ``angles.csv`` -- one row per frame: ``frame``, ``time_s``, ``valid`` (1 where
  the walker was detected inside the walker span, 0 where the values are
  interpolated or continued), ``pose`` (cycles), then the 12 angles of
  :data:`walker.body.ANGLE_NAMES` in degrees (image-plane conventions,
  DESIGN.md).
* ``angles.mot`` -- the same angles over the walker span as an OpenSim
  motion (Storage) file: a header of ``name``, ``version=1``,
  ``nRows=<rows>``, ``nColumns=<columns including time>``, ``inDegrees=yes``,
  free text, ``endheader``, then a tab-separated table whose first column is
  ``time`` (seconds). Columns carry OpenSim's gait2392 coordinate names (arms:
  the Rajagopal 2016 full-body names); see :data:`OPENSIM_COLUMNS` for the
  mapping and signs. OpenSim ignores columns a model does not have.
* ``gait_strides.csv`` -- one row per stride (:class:`walker.gait_events.Stride`).
* ``gait_events.csv`` -- one row per event: ``side``, ``event``
  (``heel_strike``/``toe_off``), ``frame`` (fractional), ``time_s``.
* ``gait_cycles.csv`` -- the normalised curves: ``percent`` (0..100) then for
  each leg and joint ``<joint>_<side>_mean`` and ``_sd`` (over strides) and the
  normative ``<joint>_norm_mean`` / ``_norm_sd``.
* ``gait_passes.csv`` -- the figures of each pass of the walker (she may turn
  round and walk back: ``meta.json["passes"]``), each pass on its own (its own
  period, walking direction, speed class and band): one row per pass and scope
  (``all``, ``near``, ``far``) with ``pass``, ``start_frame``, ``end_frame``,
  ``direction``, ``main``, ``strides``, ``cadence_steps_per_min``, mean and SD
  of stride time, stance, swing and double support, the speed class, the
  sagittal GPS and the GVS of each joint (the leg's own; ``all``: none).
* ``gait_cycles_by_pass.csv`` -- ``gait_cycles.csv`` of each pass, stacked, with
  a first column ``pass``.

``gait_events.csv`` and ``gait_strides.csv`` (the events and strides of the
whole capture) carry a ``pass`` column: the pass each one falls in.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker.body import ANGLE_NAMES
from walker.gait_events import (
    CYCLE_JOINTS,
    CYCLE_SAMPLES,
    DEFAULT_SUBJECT_HEIGHT_M,
    SIDES,
    GaitFigures,
    gait_figures,
)

__all__ = [
    "EXPORT_FILES",
    "OPENSIM_COLUMNS",
    "write_csv",
    "write_numeric_csv",
    "write_angles_csv",
    "opensim_coordinates",
    "write_mot",
    "read_mot",
    "write_events_csv",
    "write_strides_csv",
    "write_cycles_csv",
    "write_exports",
    "write_passes_csv",
    "write_cycles_by_pass_csv",
    "figures_from_meta",
    "figures_by_pass",
    "write_capture_outputs",
    "add_capture_outputs",
    "main",
]

#: Files :func:`write_capture_outputs` writes in a capture's output directory.
EXPORT_FILES: tuple[str, ...] = (
    "angles.csv",
    "angles.mot",
    "gait_events.csv",
    "gait_strides.csv",
    "gait_cycles.csv",
    "gait_cycles.png",
    "gait_passes.csv",
    "gait_cycles_by_pass.csv",
)

#: OpenSim coordinate <- walker angle and sign, ``{side}`` = ``r`` or ``l``:
#: the walker has one rigid trunk, so the pelvis takes the torso lean
#: (gait2392's ``pelvis_tilt`` is positive for a posterior tilt, so a forward
#: lean is negative) and ``lumbar_extension`` is 0; gait2392's knee angle is
#: negative in flexion.
OPENSIM_COLUMNS: tuple[tuple[str, str, float], ...] = (
    ("pelvis_tilt", "torso", -1.0),
    ("lumbar_extension", "", 0.0),
    ("hip_flexion_{side}", "hip", 1.0),
    ("knee_angle_{side}", "knee", -1.0),
    ("ankle_angle_{side}", "ankle", 1.0),
    ("arm_flex_{side}", "shoulder", 1.0),
    ("elbow_flex_{side}", "elbow", 1.0),
)


def _fmt(x: Any) -> str:
    if isinstance(x, str):
        if any(c in x for c in ',"\n'):
            return '"' + x.replace('"', '""') + '"'
        return x
    if isinstance(x, bool | np.bool_):
        return "1" if x else "0"
    if isinstance(x, int | np.integer):
        return str(int(x))
    v = float(x)
    return "nan" if not math.isfinite(v) else f"{v:.9g}"


def write_csv(path: str | Path, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    """Write a CSV with one header line (no comments), ``nan`` for missing numbers."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    lines = [",".join(columns)]
    for r in rows:
        if len(r) != len(columns):
            raise ValueError(f"row of {len(r)} values for {len(columns)} columns")
        lines.append(",".join(_fmt(v) for v in r))
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


def write_numeric_csv(
    path: str | Path, columns: Sequence[str], table: ArrayLike, integer_columns: Sequence[str] = ()
) -> Path:
    """A numeric table as CSV (one header line; ``%.9g``, integers as such, ``nan`` missing)."""
    a = np.asarray(table, dtype=float)
    a = a.reshape(-1, len(columns)) if a.size else np.zeros((0, len(columns)))
    ints = set(integer_columns)
    fmt = ["%d" if c in ints else "%.9g" for c in columns]
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("w", encoding="utf-8", newline="\n") as fh:
        fh.write(",".join(columns) + "\n")
        if a.shape[0]:
            np.savetxt(fh, a, fmt=fmt, delimiter=",")
    return p


def write_angles_csv(
    path: str | Path,
    angles: ArrayLike,
    fps: float,
    *,
    valid: ArrayLike | None = None,
    pose: ArrayLike | None = None,
) -> Path:
    """Per-frame angles as CSV (see the module docstring for the columns).

    Parameters
    ----------
    path : path
    angles : (N, 12) array_like
        Degrees, ANGLE_NAMES order.
    fps : float
    valid : (N,) array_like of bool, optional
        Default all True.
    pose : (N,) array_like, optional
        Default NaN.
    """
    a = np.asarray(angles, dtype=float).reshape(-1, len(ANGLE_NAMES))
    n = a.shape[0]
    ok = np.ones(n, bool) if valid is None else np.asarray(valid, bool).ravel()
    ps = np.full(n, np.nan) if pose is None else np.asarray(pose, dtype=float).ravel()
    if ok.size != n or ps.size != n:
        raise ValueError("valid and pose must have one value per frame")
    frames = np.arange(n, dtype=float)
    table = np.column_stack([frames, frames / fps, ok.astype(float), ps, a])
    cols = ["frame", "time_s", "valid", "pose", *ANGLE_NAMES]
    return write_numeric_csv(path, cols, table, integer_columns=("frame", "valid"))


def opensim_coordinates(
    angles: ArrayLike, near_side: str = "r"
) -> tuple[list[str], NDArray[np.float64]]:
    """Walker angles as OpenSim coordinates (:data:`OPENSIM_COLUMNS`).

    Parameters
    ----------
    angles : (N, 12) array_like
        Degrees, ANGLE_NAMES order.
    near_side : {"r", "l"}
        Which body side faced the camera (the ``near`` limbs); the far
        limbs are the other side.

    Returns
    -------
    names : list of str
    values : (N, len(names)) ndarray
        Degrees.
    """
    if near_side not in ("r", "l"):
        raise ValueError(f"near_side must be 'r' or 'l', got {near_side!r}")
    a = np.asarray(angles, dtype=float).reshape(-1, len(ANGLE_NAMES))
    far_side = "l" if near_side == "r" else "r"
    names: list[str] = []
    cols: list[NDArray[np.float64]] = []
    for pattern, joint, sign in OPENSIM_COLUMNS:
        if "{side}" not in pattern:
            names.append(pattern)
            src = a[:, ANGLE_NAMES.index(joint)] if joint else np.zeros(a.shape[0])
            cols.append(sign * src if joint else src)
            continue
        for walker_side, os_side in (("near", near_side), ("far", far_side)):
            names.append(pattern.format(side=os_side))
            cols.append(sign * a[:, ANGLE_NAMES.index(f"{joint}_{walker_side}")])
    return names, np.stack(cols, axis=1)


def write_mot(
    path: str | Path,
    time_s: ArrayLike,
    columns: Sequence[str],
    values: ArrayLike,
    *,
    name: str = "walker capture",
    notes: Sequence[str] = (),
) -> Path:
    """Write an OpenSim motion (Storage, version 1) file, angles in degrees.

    Parameters
    ----------
    path : path
    time_s : (N,) array_like
        Seconds, increasing.
    columns : sequence of str
        Names of the data columns (``time`` is added in front).
    values : (N, len(columns)) array_like
    name : str
        First header line.
    notes : sequence of str
        Free-text lines placed before ``endheader`` (OpenSim skips them).
    """
    t = np.asarray(time_s, dtype=float).ravel()
    v = np.asarray(values, dtype=float).reshape(t.size, len(columns))
    if not np.all(np.isfinite(v)) or not np.all(np.isfinite(t)):
        raise ValueError("OpenSim motion values must be finite")
    if "\n" in name or any("\n" in s or s.strip() == "endheader" for s in notes):
        raise ValueError("header lines must be single lines and not 'endheader'")
    header = [
        name,
        "version=1",
        f"nRows={t.size}",
        f"nColumns={len(columns) + 1}",
        "inDegrees=yes",
        *notes,
        "endheader",
        "\t".join(["time", *columns]),
    ]
    body = ["\t".join(f"{x:.6f}" for x in (t[i], *v[i])) for i in range(t.size)]
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("\n".join(header + body) + "\n", encoding="utf-8")
    return p


def read_mot(path: str | Path) -> tuple[dict[str, str], list[str], NDArray[np.float64]]:
    """Read an OpenSim ``.mot``/``.sto`` file (version 1 header).

    Returns
    -------
    header : dict
        ``name`` (the first line) and every ``key=value`` line before
        ``endheader``.
    columns : list of str
        Column labels, ``time`` first.
    data : (nRows, nColumns) ndarray
    """
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    try:
        end = next(i for i, line in enumerate(lines) if line.strip() == "endheader")
    except StopIteration:
        raise ValueError(f"{path}: no endheader line") from None
    header = {"name": lines[0].strip()}
    for line in lines[1:end]:
        if "=" in line:
            k, v = line.split("=", 1)
            header[k.strip()] = v.strip()
    columns = lines[end + 1].split("\t")
    rows = [[float(x) for x in line.split("\t")] for line in lines[end + 2 :] if line.strip()]
    data = np.array(rows, dtype=float).reshape(len(rows), len(columns))
    return header, columns, data


def _pass_of(t: float, passes: Sequence[tuple[int, int]] | None) -> int:
    """Index of the pass holding frame ``t`` (0 without passes; -1 outside every pass)."""
    if not passes:
        return 0
    for k, (s0, s1) in enumerate(passes):
        if s0 - 0.5 <= t <= s1 + 0.5:
            return k
    return -1


def write_events_csv(
    path: str | Path,
    fig: GaitFigures,
    fps: float,
    passes: Sequence[tuple[int, int]] | None = None,
) -> Path:
    """One row per gait event, in time order (``pass``: see :func:`_pass_of`)."""
    rows: list[list[Any]] = []
    for kind in ("heel_strike", "toe_off"):
        for side in SIDES:
            for t in getattr(fig.events, kind)[side]:
                rows.append([side, kind, float(t), float(t) / fps, _pass_of(float(t), passes)])
    rows.sort(key=lambda r: r[2])
    return write_csv(path, ["side", "event", "frame", "time_s", "pass"], rows)


def write_strides_csv(
    path: str | Path, fig: GaitFigures, passes: Sequence[tuple[int, int]] | None = None
) -> Path:
    """One row per stride (:meth:`walker.gait_events.Stride.as_row`) and the pass
    its first heel strike falls in."""
    cols = [
        "side",
        "start_frame",
        "end_frame",
        "start_s",
        "stride_frames",
        "stride_s",
        "cadence_steps_per_min",
        "toe_off_frame",
        "stance_pct",
        "swing_pct",
        "opposite_foot_off_pct",
        "opposite_foot_contact_pct",
        "double_support_pct",
    ]
    rows = []
    for s in fig.strides:
        r = s.as_row()
        rows.append([r[c] for c in cols] + [_pass_of(s.start, passes)])
    return write_csv(path, [*cols, "pass"], rows)


def _cycles_table(fig: GaitFigures) -> tuple[list[str], NDArray[np.float64]]:
    cols = ["percent"]
    data: list[NDArray[np.float64]] = [np.linspace(0.0, 100.0, CYCLE_SAMPLES)]
    for joint in CYCLE_JOINTS:
        for side in SIDES:
            m, sd = fig.curve_stats(side, joint)
            cols += [f"{joint}_{side}_mean", f"{joint}_{side}_sd"]
            data += [m, sd]
        band = fig.normative.get(joint)
        if band is not None:
            cols += [f"{joint}_norm_mean", f"{joint}_norm_sd"]
            data += [band.mean, band.sd]
    return cols, np.stack(data, axis=1)


def write_cycles_csv(path: str | Path, fig: GaitFigures) -> Path:
    """Normalised cycle curves: mean and SD over strides per leg, and the normative band."""
    cols, table = _cycles_table(fig)
    return write_numeric_csv(path, cols, table)


def write_cycles_by_pass_csv(path: str | Path, figs: Sequence[GaitFigures]) -> Path:
    """:func:`write_cycles_csv` of each pass, stacked, with a first column ``pass``."""
    tables = []
    cols: list[str] = []
    for k, fig in enumerate(figs):
        cols, table = _cycles_table(fig)
        tables.append(np.column_stack([np.full(table.shape[0], float(k)), table]))
    if not tables:
        raise ValueError("no pass")
    return write_numeric_csv(
        path, ["pass", *cols], np.concatenate(tables), integer_columns=("pass",)
    )


#: Figures of each scope in ``gait_passes.csv``: summary key -> column stem.
_PASS_STATS = ("stride_s", "stride_frames", "stance_pct", "swing_pct", "double_support_pct")


def write_passes_csv(
    path: str | Path, passes: Sequence[dict[str, Any]], figs: Sequence[GaitFigures]
) -> Path:
    """One row per pass and scope (``all``, ``near``, ``far``): the pass's own figures.

    ``passes``: the pass entries (``start``, ``end``, ``direction``, ``main``);
    ``figs``: the figures of each pass (:func:`figures_by_pass`).
    """
    cols = ["pass", "start_frame", "end_frame", "direction", "main", "scope", "strides"]
    cols += ["cadence_steps_per_min"]
    for stem in _PASS_STATS:
        cols += [f"{stem}_mean", f"{stem}_sd"]
    cols += ["speed_class", "gps_sagittal_deg"]
    cols += [f"gvs_{j}_deg" for j in CYCLE_JOINTS]
    rows: list[list[Any]] = []
    for k, (p, fig) in enumerate(zip(passes, figs, strict=True)):
        summ = fig.summary
        for scope in ("all", *SIDES):
            part = summ[scope]
            if scope == "all":
                cad = fig.cadence_steps_per_min
            else:
                c = part["cadence_steps_per_min"]["mean"]
                cad = math.nan if c is None else c
            row: list[Any] = [k, int(p["start"]), int(p["end"]), int(p.get("direction", 1))]
            row += [bool(p.get("main", len(passes) == 1)), scope, int(part["stride_s"]["n"]), cad]
            for stem in _PASS_STATS:
                for stat in ("mean", "sd"):
                    v = part[stem][stat]
                    row.append(math.nan if v is None else v)
            row += [str(fig.speed.get("class", "")), fig.gps_deg]
            dev = fig.deviation.get(scope, {})
            row += [dev.get(j, {}).get("gvs_deg", math.nan) for j in CYCLE_JOINTS]
            rows.append(row)
    return write_csv(path, cols, rows)


def write_exports(
    out_dir: str | Path,
    angles: ArrayLike,
    fps: float,
    fig: GaitFigures | None,
    *,
    valid: ArrayLike | None = None,
    pose: ArrayLike | None = None,
    span: tuple[int, int] | None = None,
    near_side: str = "r",
    source: str = "",
    passes: Sequence[dict[str, Any]] | None = None,
    pass_figures: Sequence[GaitFigures] | None = None,
) -> dict[str, Path]:
    """Write every export of a capture into ``out_dir``.

    Parameters
    ----------
    out_dir : path
    angles : (N, 12) array_like
    fps : float
    fig : GaitFigures or None
        Without it only the angle files are written.
    valid, pose : (N,) array_like, optional
        See :func:`write_angles_csv`.
    span : (int, int), optional
        First and last frame (inclusive) written to the ``.mot``; default all.
    near_side : {"r", "l"}
        Body side of the near limbs in the ``.mot`` column names.
    source : str
        Named in the ``.mot`` header notes.
    passes : sequence of dict, optional
        The walker's passes (``start``, ``end``, ``direction``, ``main``;
        ``meta.json["passes"]``): the ``pass`` column of the events and strides.
    pass_figures : sequence of GaitFigures, optional
        The figures of each pass (:func:`figures_by_pass`), with ``passes``:
        ``gait_passes.csv`` and ``gait_cycles_by_pass.csv``.

    Returns
    -------
    dict name -> Path
        ``angles_csv``, ``angles_mot`` and, with ``fig``, ``gait_events_csv``,
        ``gait_strides_csv``, ``gait_cycles_csv``; with ``pass_figures`` too,
        ``gait_passes_csv`` and ``gait_cycles_by_pass_csv``.
    """
    out = Path(out_dir)
    a = np.asarray(angles, dtype=float).reshape(-1, len(ANGLE_NAMES))
    files = {"angles_csv": write_angles_csv(out / "angles.csv", a, fps, valid=valid, pose=pose)}
    s0, s1 = (0, a.shape[0] - 1) if span is None else (int(span[0]), int(span[1]))
    names, vals = opensim_coordinates(a[s0 : s1 + 1], near_side)
    frames = np.arange(s0, s1 + 1)
    notes = [
        "",
        "Joint angles from walker capture (monocular side view, sagittal plane only).",
        f"Source: {source}" if source else "Source: walker capture",
        f"Frames {s0}..{s1} of the video at {fps:g} fps; time = frame / fps.",
        f"near (camera-facing) limbs = side {near_side}; pelvis_tilt = -torso lean, "
        "knee_angle = -knee flexion. Angles are in degrees.",
        "",
    ]
    files["angles_mot"] = write_mot(out / "angles.mot", frames / fps, names, vals, notes=notes)
    ranges = None if passes is None else [(int(q["start"]), int(q["end"])) for q in passes]
    if fig is not None:
        files["gait_events_csv"] = write_events_csv(out / "gait_events.csv", fig, fps, ranges)
        files["gait_strides_csv"] = write_strides_csv(out / "gait_strides.csv", fig, ranges)
        files["gait_cycles_csv"] = write_cycles_csv(out / "gait_cycles.csv", fig)
    if passes is not None and pass_figures:
        files["gait_passes_csv"] = write_passes_csv(out / "gait_passes.csv", passes, pass_figures)
        files["gait_cycles_by_pass_csv"] = write_cycles_by_pass_csv(
            out / "gait_cycles_by_pass.csv", pass_figures
        )
    return files


# --------------------------------------------------------------------------- capture


def _angles_from_meta(meta: dict[str, Any]) -> NDArray[np.float64]:
    return np.stack([np.asarray(meta["angles_deg"][n], dtype=float) for n in ANGLE_NAMES], axis=1)


#: Frames on each side of a turn between two passes left out of the events, as a
#: fraction of the period (the walker slows down and turns; not side-on walking).
TURN_MARGIN = 0.25


def _pass_entries(meta: dict[str, Any]) -> list[dict[str, Any]]:
    """The pass entries of ``meta.json`` in time order (one pass: the walker span,
    with the capture's direction and period)."""
    n = int(meta["frames"])
    out = [dict(p) for p in (meta.get("passes") or []) if "start" in p and "end" in p]
    if not out:
        s0, s1 = meta.get("walker_span", [0, n - 1])
        out = [{"start": int(s0), "end": int(s1), "main": True}]
    out.sort(key=lambda p: (int(p["start"]), int(p["end"])))
    for p in out:
        p.setdefault("direction", int(meta.get("direction", 1)))
        p.setdefault("period_frames", meta.get("period_frames"))
        p.setdefault("main", len(out) == 1)
    return out


def _passes_from_meta(meta: dict[str, Any]) -> list[tuple[int, int]]:
    """``(first, last)`` frames of each pass (one pass: the walker span)."""
    return [(int(p["start"]), int(p["end"])) for p in _pass_entries(meta)]


def turns_between(passes: list[tuple[int, int]]) -> list[float]:
    """Frames where the walker turned round: midway between consecutive passes."""
    return [0.5 * (passes[k][1] + passes[k + 1][0]) for k in range(len(passes) - 1)]


def turns_from_meta(meta: dict[str, Any]) -> list[float]:
    """:func:`turns_between` the passes of a capture's meta.json."""
    return turns_between(_passes_from_meta(meta))


def _valid_from_meta(meta: dict[str, Any], only: int | None = None) -> NDArray[np.bool_]:
    """Frames with the walker detected inside a pass, turns between passes left out
    (``only``: inside that pass alone)."""
    n = int(meta["frames"])
    valid = np.asarray(meta.get("walker_detected", [True] * n), dtype=bool)
    inside = np.zeros(n, bool)
    passes = _passes_from_meta(meta)
    margin = int(math.ceil(TURN_MARGIN * float(meta.get("period_frames", 0.0))))
    for k, (s0, s1) in enumerate(passes):
        if only is not None and k != only:
            continue
        a = s0 + (margin if k > 0 else 0)
        b = s1 - (margin if k < len(passes) - 1 else 0)
        inside[max(a, 0) : min(b, n - 1) + 1] = True
    out: NDArray[np.bool_] = valid & inside
    return out


def figures_from_meta(
    meta: dict[str, Any], subject_height_m: float = DEFAULT_SUBJECT_HEIGHT_M
) -> GaitFigures:
    """Gait figures of a capture from the content of its ``meta.json``.

    Events only in frames where the walker was detected inside the walker
    span; the capture's period sets the extremum windows; torso, heights and
    homographies give the step length for the speed matching, whose
    Schwartz class calibrates the events and gives the band. A walker who
    turned round: the cadence fit takes each pass's heel strikes as a run of
    its own (:func:`turns_from_meta`).
    """
    hs = meta.get("homographies")
    return gait_figures(
        _angles_from_meta(meta),
        float(meta["fps"]),
        _valid_from_meta(meta),
        float(meta["period_frames"]),
        torso=np.asarray(meta["torso"], dtype=float),
        body_height=np.asarray(meta["body_height_px"], dtype=float),
        direction=int(meta.get("direction", 1)),
        homographies=None if hs is None else np.asarray(hs, dtype=float),
        subject_height_m=subject_height_m,
        breaks=turns_from_meta(meta),
    )


def figures_by_pass(
    meta: dict[str, Any], subject_height_m: float = DEFAULT_SUBJECT_HEIGHT_M
) -> list[tuple[dict[str, Any], GaitFigures]]:
    """The gait figures of each pass of the walker on its own.

    A walker who turns round and walks back is captured as several passes
    (``meta["passes"]``, in time order). Each pass gets :func:`figures_from_meta`
    restricted to its frames (the turn margins left out as for the whole
    capture), with its own period (the extremum windows), walking direction
    (the step length) and so its own speed class, calibration and band.

    Returns
    -------
    list of (pass entry, GaitFigures)
        The pass entry has at least ``start``, ``end``, ``direction``, ``main``
        and ``period_frames``.
    """
    hs = meta.get("homographies")
    out = []
    for k, p in enumerate(_pass_entries(meta)):
        period = p.get("period_frames") or meta["period_frames"]
        fig = gait_figures(
            _angles_from_meta(meta),
            float(meta["fps"]),
            _valid_from_meta(meta, only=k),
            float(period),
            torso=np.asarray(meta["torso"], dtype=float),
            body_height=np.asarray(meta["body_height_px"], dtype=float),
            direction=int(p["direction"]),
            homographies=None if hs is None else np.asarray(hs, dtype=float),
            subject_height_m=subject_height_m,
        )
        out.append((p, fig))
    return out


def _pass_summary(k: int, p: dict[str, Any], fig: GaitFigures) -> dict[str, Any]:
    """One entry of ``meta["gait"]["by_pass"]``: the pass and its figures."""
    head = {
        "pass": k,
        "start": int(p["start"]),
        "end": int(p["end"]),
        "direction": int(p["direction"]),
        "main": bool(p["main"]),
        "period_frames": p.get("period_frames"),
    }
    curves = {
        side: {
            j: dict(
                zip(
                    ("mean", "sd"),
                    (np.round(v, 3).tolist() for v in fig.curve_stats(side, j)),
                    strict=True,
                )
            )
            for j in fig.curves.get(side, {})
        }
        for side in SIDES
    }
    return {**head, **fig.summary, "cycles": curves}


def _json_safe(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(float(x)) else None
    return x


def write_capture_outputs(
    out_dir: str | Path,
    meta: dict[str, Any],
    *,
    near_side: str = "r",
    subject_height_m: float = DEFAULT_SUBJECT_HEIGHT_M,
) -> tuple[dict[str, Path], dict[str, Any]]:
    """Gait figures, the cycle plot and every export of a capture.

    Parameters
    ----------
    out_dir : path
        The capture's output directory.
    meta : dict
        The capture's ``meta.json`` content (before it is written).
    near_side : {"r", "l"}
        Body side of the near limbs in ``angles.mot``.
    subject_height_m : float
        Standing height assumed by the speed matching.

    Returns
    -------
    files : dict name -> Path
        ``angles_csv``, ``angles_mot``, ``gait_events_csv``,
        ``gait_strides_csv``, ``gait_cycles_csv``, ``gait_cycles_plot``,
        ``gait_passes_csv``, ``gait_cycles_by_pass_csv``.
    gait : dict
        JSON-ready summary for ``meta.json["gait"]`` (cadence, stride time,
        stance/swing/double support per leg, events, deviation scores, speed
        matching; NaN as null), with ``passes`` (``[first, last]`` frames) and
        ``by_pass``: the same figures for each pass on its own
        (:func:`figures_by_pass`) with its ``start``, ``end``, ``direction``,
        ``main``, ``period_frames`` and ``cycles`` (side -> joint -> ``mean``
        and ``sd`` over 0..100 % of the cycle, degrees).
    """
    from walker.gait_plot import plot_gait_cycles  # cv2 drawing, only here

    out = Path(out_dir)
    fig = figures_from_meta(meta, subject_height_m)
    passes = _passes_from_meta(meta)
    by_pass = figures_by_pass(meta, subject_height_m)
    s0, s1 = passes[0][0], passes[-1][1]
    files = write_exports(
        out,
        _angles_from_meta(meta),
        float(meta["fps"]),
        fig,
        valid=_valid_from_meta(meta),
        pose=np.asarray(meta["pose"], dtype=float) if "pose" in meta else None,
        span=(int(s0), int(s1)),
        near_side=near_side,
        source=str(meta.get("source", "")),
        passes=[p for p, _ in by_pass],
        pass_figures=[f for _, f in by_pass],
    )
    files["gait_cycles_plot"] = out / "gait_cycles.png"
    plot_gait_cycles(fig, files["gait_cycles_plot"])
    summary = dict(fig.summary)
    summary["passes"] = [list(p) for p in passes]
    summary["by_pass"] = [_pass_summary(k, p, f) for k, (p, f) in enumerate(by_pass)]
    return files, _json_safe(summary)


def add_capture_outputs(
    out_dir: str | Path,
    meta: dict[str, Any],
    files: dict[str, Path] | None = None,
    **kwargs: Any,
) -> dict[str, Path]:
    """Write the gait outputs of a capture and list them in ``meta`` (in place).

    Adds ``meta["gait"]`` (the summary), ``meta["exports"]`` (name -> path
    relative to ``out_dir``) and the same entries to ``meta["files"]``; adds
    the paths to ``files`` when given. Keyword arguments go to
    :func:`write_capture_outputs`.
    """
    out = Path(out_dir)
    new, gait = write_capture_outputs(out, meta, **kwargs)
    meta["gait"] = gait
    meta["exports"] = {k: str(p.relative_to(out)) for k, p in new.items()}
    meta.setdefault("files", {}).update(meta["exports"])
    if files is not None:
        files.update(new)
    return new


def main(argv: list[str] | None = None) -> int:
    """``python -m walker.exports CAPTURE_DIR``: (re)write the gait outputs of a capture."""
    import argparse
    import json

    ap = argparse.ArgumentParser(
        prog="python -m walker.exports",
        description="write the gait figures and exports of a finished walker capture "
        "(CAPTURE_DIR/meta.json) and list them in its meta.json",
    )
    ap.add_argument("capture_dir", type=Path)
    ap.add_argument(
        "--near-side",
        choices=("r", "l"),
        default="r",
        help="body side facing the camera, for the .mot column names (default r)",
    )
    ap.add_argument(
        "--height-m",
        type=float,
        default=DEFAULT_SUBJECT_HEIGHT_M,
        help="standing height assumed for the speed matching (default 1.70)",
    )
    args = ap.parse_args(argv)
    meta_path = args.capture_dir / "meta.json"
    if not meta_path.is_file():
        print(f"python -m walker.exports: error: no {meta_path}")
        return 1
    meta = json.loads(meta_path.read_text(encoding="utf-8"))
    files = add_capture_outputs(
        args.capture_dir, meta, near_side=args.near_side, subject_height_m=args.height_m
    )
    meta_path.write_text(
        json.dumps(meta, allow_nan=False, separators=(",", ":")) + "\n", encoding="utf-8"
    )
    g = meta["gait"]
    cad = g["cadence_steps_per_min"]
    stance = g["all"]["stance_pct"]["mean"]
    print(
        f"{g['strides']} strides, cadence "
        + (f"{cad:.1f} steps/min" if cad is not None else "n/a")
        + ", stance "
        + (f"{stance:.1f} %" if stance is not None else "n/a")
        + f", band {g['speed_matching']['normative_model']}"
    )
    for name, path in files.items():
        print(f"  {name}: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
