"""Ingestion: flight logs -> clean, segmented :class:`~sysid.data.dataset.Dataset` (one per log).

Steps, in order: read the log with the reader of its format
(:mod:`sysid.data.logs.registry`); check values and timestamps
(:mod:`sysid.data.quality`); find frozen frames (the mocap repeating its last
position bit for bit, :func:`sysid.data.quality.find_frozen`) and treat them as
missing; rotate into the paper frame (z down, :mod:`sysid.data.frames`; a
position-only pose stream has no attitude to rotate); flag outliers; put the
pose on a uniform grid at the mocap rate (linear interpolation between
neighbouring frames and across gaps of at most ``gap_max``,
:data:`GAP_MAX_S` by default, which stay inside their segment flagged
``interpolated``: not measured, see :attr:`Dataset.measured`; longer gaps stay
NaN and invalid, and split segments); hold the reference -- and its velocity and acceleration when the log
carries them -- by zero-order hold (references are piecewise constant, never
interpolated), taking for each grid sample the reference in force at the time
of its mocap frame (at a ``--rate`` other than the mocap rate: at the grid
time); segment (:mod:`sysid.data.segmentation`); estimate the velocity
(:mod:`sysid.data.velocity`) separately on each valid stretch, using measured samples
only.

Timestamps stay int64 nanoseconds until the grid is made; the grid starts at
the first good pose frame (``metadata['t0_ns']``) and ``Dataset.t`` is seconds
since then.

Dataset metadata written here (JSON values):

``source``, ``sha256``, ``format``, ``sysid_version``
    the log, its digest (the dataset id), its format, the producing version
``topics``, ``types``, ``reader_options``
    pose and reference topic (or column group) and message type; rigid body,
    column mapping, ... as passed to the reader
``pose_field``, ``pose_frames``
    only for poses read generically: the field path used, and for ``/tf`` the
    ``parent`` (the frame the pose is in) and ``child`` frame ids
``frame``
    ``source`` frame used, ``declared`` by the log, ``target`` (``ned``), the
    rotation ``matrix`` M and its ``rule``
``time_source``, ``t0_ns``, ``rate_hz``, ``mocap_rate_hz``, ``rate_source``
``n_frames``, ``n_missing_frames``, ``n_reference_messages``
``orientation``
    whether the pose stream carries an attitude (False: position-only mocap,
    quaternion columns all NaN)
``reference_channels``
    ``position`` [, ``velocity``] [, ``acceleration``]: what the reference holds
``gaps``
    one entry per gap: ``start_s``, ``end_s`` (good frames around it, grid
    time), ``length_s``, ``n_missing``, ``interpolated``
``quality``
    duplicate timestamps and the policy, reference duplicates, rate changes,
    outliers (count, grid indices, thresholds), level shifts, ``frozen``
    (``runs``, ``frames``, ``longest_s``, the run times and the rule's
    parameters), counts of interpolated and invalid samples, ``measured`` (the
    rule, and the samples and seconds inside segments that are not measured)
``segmentation``
    reference ``steps`` (index, axis, before, after, t_s; the first 1000 of
    ``n_steps``: a trajectory reference changes at every sample), airborne ``phases``,
    ``dropped`` short segments, ``airborne_s`` and ``kept_s``, the ``summary`` line
    (:func:`kept_summary`; also in ``warnings`` when anything was bridged, split or
    dropped), and the thresholds used
``segments``, ``velocity`` (method, model, R, Q and their units),
``gap_interpolate_max_s``, ``reader_warnings``, ``warnings`` (every tolerated finding)
"""

from __future__ import annotations

import inspect
from pathlib import Path

import numpy as np

from sysid import __version__, allocator

from sysid.data import frames, quality
from sysid.data.dataset import Dataset
from sysid.errors import InputError, LogFormatError
from sysid.data.logs import reader, registry
from sysid.data.logs.types import RawLog, check_time_source
from sysid.progress import start
from sysid.data.segmentation import segment
from sysid.data.velocity import METHODS, estimate_velocity

GAP_MAX_S = 0.5
"""Default longest gap of the measured pose bridged inside a segment [s] (``--gap-max``):
a mocap that loses the body for 0.1 to 0.3 s on fast edges keeps its flight whole.
The reference is known throughout; the output samples of a bridged gap are missing
(interpolated only to stay finite) and identification and validation treat them so.
It was 0.05 s, which cut such flights into pieces too short to keep."""


def ingest(paths: list, *, progress=None, **options) -> list[Dataset]:
    """Ingest every log of ``paths``; one :class:`Dataset` per log, in order.

    Parameters
    ----------
    paths : list of str or Path, log files (or ROS 2 bag directories)
    progress : sysid.progress.ProgressSink, optional, reports the reading and processing of each long log
    **options : see :func:`ingest_log`
    """
    if isinstance(paths, (str, Path)):
        raise TypeError("ingest() takes a list of paths; use ingest_log() for one log")
    return [ingest_log(p, progress=progress, **options) for p in paths]


READER_FLAGS = reader.FLAGS
"""Reader options ingestion forwards (when given) and the command-line flag of each
(:class:`sysid.data.logs.reader.ReaderOptions`)."""


def read_log(
    path,
    *,
    fmt: str | None = None,
    pose_topic: str | None = None,
    ref_topic: str | None = None,
    time_source: str = "header",
    progress=None,
    **reader_options,
) -> RawLog:
    """Read one log with the reader of its format (detected unless ``fmt`` is given).

    ``reader_options`` (keys of :data:`READER_FLAGS`) are passed on when not None;
    one the format's reader does not take is an :class:`~sysid.errors.InputError`.
    ``progress`` (a :class:`sysid.progress.ProgressSink`) goes to readers that report
    progress (MCAP); the others read without reporting.
    """
    path = str(path)
    check_time_source(time_source)
    fmt = fmt or registry.detect(path)
    if fmt not in registry.FORMATS:
        raise InputError("--format", f"unknown log format {fmt!r}; expected one of {', '.join(registry.FORMATS)}")
    registry.check_path(path, fmt)
    opts = reader.ReaderOptions(pose_topic=pose_topic, ref_topic=ref_topic, time_source=time_source,
                                **_options_for(fmt, path, reader_options))
    return reader.read(path, fmt, opts, progress=progress)


def list_channels(path, *, fmt: str | None = None, **reader_options):
    """Channels of one log (see :func:`sysid.data.logs.registry.module` ``.list_channels``)."""
    path = str(path)
    fmt = fmt or registry.detect(path)
    if fmt not in registry.FORMATS:
        raise InputError("--format", f"unknown log format {fmt!r}; expected one of {', '.join(registry.FORMATS)}")
    registry.check_path(path, fmt)
    lister = registry.module(fmt).list_channels
    accepted = inspect.signature(lister).parameters
    kwargs = {k: v for k, v in reader_options.items() if v is not None and k in accepted}
    return fmt, lister(path, **kwargs)


def list_notes(path, *, fmt: str, **reader_options) -> list[str]:
    """Lines ``sysid ingest --list`` prints under the table of a log (the format module's
    ``list_notes``, e.g. a CSV's proposed ``--columns`` mapping); empty if it has none."""
    fn = getattr(registry.module(fmt), "list_notes", None)
    if fn is None:
        return []
    accepted = inspect.signature(fn).parameters
    return fn(str(path), **{k: v for k, v in reader_options.items() if v is not None and k in accepted})


def _options_for(fmt, path, options):
    unknown = set(options) - set(READER_FLAGS)
    if unknown:
        raise TypeError(f"unknown reader option(s): {', '.join(sorted(unknown))}")
    accepted = registry.module(fmt).OPTIONS
    kwargs = {}
    for name, value in options.items():
        if value is None:
            continue
        if name not in accepted:
            raise InputError(READER_FLAGS[name], f"does not apply to {fmt} logs ({path})")
        kwargs[name] = value
    return kwargs


def ingest_log(
    path,
    *,
    format: str | None = None,
    pose_topic: str | None = None,
    ref_topic: str | None = None,
    time_source: str = "header",
    rigid_body: str | None = None,
    columns: dict | None = None,
    ref_field: str | None = None,
    ref_velocity_field: str | None = None,
    ref_acceleration_field: str | None = None,
    reference: str | None = None,
    pose_field: str | None = None,
    child_frame: str | None = None,
    time_unit: str | None = None,
    salvage: bool = False,
    progress=None,
    **options,
) -> Dataset:
    """Read and ingest one log.

    Parameters
    ----------
    path : str or Path, log file or ROS 2 bag directory
    format : str, log format (a key of :data:`sysid.data.logs.registry.FORMATS`); detected if None
    pose_topic, ref_topic : str, topic (or column group) of the pose and the reference
    time_source : ``header`` (message stamps) or ``log`` (recording time)
    rigid_body : str, rigid body name (Motive; mocap4r2 RigidBodies)
    columns : dict, column mapping for plain CSV logs
    ref_field : str, field path of the reference in a message of another type (bags, MCAP)
    ref_velocity_field, ref_acceleration_field : str, field paths of the reference
        velocity and acceleration (see :mod:`sysid.data.logs.setpoint`)
    reference : str, side reference file of a Motive export
    pose_field : str, field path of the pose in a message of another type (bags, MCAP; :mod:`sysid.data.logs.posefield`)
    child_frame : str, child frame id of the body on a ``/tf`` topic (:mod:`sysid.data.logs.tf`)
    time_unit : {'s', 'ms', 'us', 'ns'}, unit of a plain CSV's time column (default: detected)
    salvage : bool, read a damaged MCAP or ROS 1 bag whatever it loses (:mod:`sysid.data.logs.salvage`)
    progress : sysid.progress.ProgressSink, optional, reports the reading and processing of a long log
    **options : see :func:`ingest_raw`
    """
    chosen = {"rigid_body": rigid_body, "columns": columns, "ref_field": ref_field,
              "ref_velocity_field": ref_velocity_field, "ref_acceleration_field": ref_acceleration_field,
              "reference": reference, "pose_field": pose_field, "child_frame": child_frame, "time_unit": time_unit,
              "salvage": salvage or None}
    chosen = {k: v for k, v in chosen.items() if v is not None}
    allocator.tune()  # chunk-sized buffers reused, not faulted in afresh (sysid.allocator)
    raw = _HandedOver(read_log(path, fmt=format, pose_topic=pose_topic, ref_topic=ref_topic,
                               time_source=time_source, progress=progress, **chosen))
    ds = ingest_raw(
        raw,
        reader_options={k: str(v) if k == "reference" else v for k, v in chosen.items()},
        progress=progress, **options,
    )
    allocator.release()  # the working arrays freed on return, before the caller writes the dataset
    return ds


def ingest_raw(
    raw: RawLog,
    *,
    frame: str | None = None,
    rate: float | None = None,
    velocity: str = "smoother",
    kf_r=1e-6,
    kf_q=0.01,
    gap_max: float = GAP_MAX_S,
    drop_duplicates: bool = False,
    v_max: float = 10.0,
    outlier_tolerance: float = 0.01,
    altitude_min: float = 0.1,
    settle_s: float = 1.0,
    landing_margin_s: float = 1.0,
    min_segment: float = 3.0,
    max_position: float = 50.0,
    freeze_max: float = 1.0,
    reader_options: dict | None = None,
    progress=None,
) -> Dataset:
    """Turn the streams of one log into a dataset.

    Parameters
    ----------
    raw : RawLog, what a reader returned (source frame, int64 ns timestamps)
    frame : str, source frame (``enu``, ``nwu``, ``motive-yup``, ``ned``); default the log's own
    rate : float, grid rate [Hz]; default the mocap rate, estimated from the frame times
    velocity : ``smoother`` (RTS, default) or ``filter`` (causal Kalman filter)
    kf_r : float or (3,), position measurement variance [m^2]
    kf_q : float or (3,), white-acceleration intensity [m^2/s^3]
    gap_max : float, longest gap of the pose bridged inside a segment [s] (interpolated,
        flagged, and treated as missing output downstream); longer gaps split segments
    drop_duplicates : bool, drop frames with a repeated timestamp (warning) instead of failing
    v_max : float, fastest physically possible speed [m/s]; faster jumps are outliers
    outlier_tolerance : float, noise allowance of the outlier test [m]
    altitude_min : float, airborne above this altitude [m]
    settle_s, landing_margin_s : float, trimmed after take-off and before landing [s]
    min_segment : float, shortest segment kept [s]
    max_position : float, largest plausible |coordinate| [m]; beyond it the log is not in metres
    freeze_max : float, longest run of frozen frames [s] (:func:`sysid.data.quality.find_frozen`);
        0 turns the frozen-frame detection off
    reader_options : dict, reader options used (recorded in the metadata)
    progress : sysid.progress.ProgressSink, optional, reports the steps of a long log (checks,
        frame, outliers, grid, segments and velocity)

    Returns
    -------
    Dataset, with ``metadata`` describing the source, choices and findings.
    """
    if isinstance(raw, _HandedOver):  # from ingest_log, which keeps no reference to it
        box = raw
        raw, box.raw = box.raw, None
        del box
    path = raw.path
    frame = frame or raw.frame
    if frame not in frames.FRAMES:
        raise InputError("--frame", f"unknown frame {frame!r}; expected one of {', '.join(frames.FRAMES)}")
    if velocity not in METHODS:
        raise InputError("--velocity", f"must be one of {', '.join(METHODS)}, got {velocity!r}")
    if rate is not None and not (np.isfinite(rate) and rate > 0):
        raise InputError("--rate", f"must be a positive rate in Hz, got {rate!r}")
    if not (np.isfinite(freeze_max) and freeze_max >= 0):
        raise InputError("--freeze-max", f"must be a duration >= 0 in seconds, got {freeze_max!r}")
    warnings = list(raw.warnings)
    origin = {
        "sha256": raw.sha256,
        "format": raw.format,
        "topics": {"pose": raw.pose.source, "reference": raw.reference.source},
        "types": {"pose": raw.pose.type_name, "reference": raw.reference.type_name},
        **_pose_origin(raw.pose),
    }
    declared, time_source, reader_warnings = raw.frame, raw.time_source, list(raw.warnings)

    with start(progress, 5, f"ingesting {Path(path).name}", items=int(np.size(raw.pose.t_ns))) as bar:
        # -- raw streams: values, timestamps ------------------------------------------
        pose_t = np.asarray(raw.pose.t_ns, dtype=np.int64)
        pos_src = np.asarray(raw.pose.position, dtype=float).reshape(-1, 3)
        quat_src = np.asarray(raw.pose.quaternion, dtype=float).reshape(-1, 4)
        if not (pose_t.size == pos_src.shape[0] == quat_src.shape[0]):
            raise LogFormatError(path, "pose timestamps, positions and quaternions differ in length")
        missing = quality.missing_frames(path, pos_src, quat_src)
        keep, ts_warn = quality.check_pose_timestamps(path, pose_t, drop_duplicates=drop_duplicates)
        warnings += ts_warn
        n_dup = int((~keep).sum())
        if not keep.all():
            pose_t, pos_src, quat_src, missing = pose_t[keep], pos_src[keep], quat_src[keep], missing[keep]
        keep, stray_warn = quality.stray_stamps(path, pose_t)  # a damaged stamp days away
        warnings += stray_warn
        if not keep.all():
            pose_t, pos_src, quat_src, missing = pose_t[keep], pos_src[keep], quat_src[keep], missing[keep]
        orientation = bool(np.isfinite(quat_src).any())

        ref_t = np.asarray(raw.reference.t_ns, dtype=np.int64)
        ref_src = np.asarray(raw.reference.position, dtype=float).reshape(-1, 3)
        if ref_t.size != ref_src.shape[0]:
            raise LogFormatError(path, "reference timestamps and values differ in length")
        ref_extra = {}  # reference velocity / acceleration, source frame
        for name in ("velocity", "acceleration"):
            values = getattr(raw.reference, name)
            if values is None:
                continue
            values = np.asarray(values, dtype=float).reshape(-1, 3)
            if values.shape[0] != ref_t.size:
                raise LogFormatError(path, f"reference timestamps and {name} values differ in length")
            quality.check_reference_values(path, values, field=f"reference {name}")
            ref_extra[name] = values
        quality.check_reference_values(path, ref_src)
        quality.check_units(path, "pose position", pos_src, max_abs=max_position)
        quality.check_units(path, "reference", ref_src, max_abs=max_position)
        frames.check_vertical(path, frame, pos_src, given=frame != declared)  # the data's altitude axis is the frame's
        rkeep, n_ref_dup = quality.check_reference_timestamps(path, ref_t)
        ref_t, ref_src = ref_t[rkeep], ref_src[rkeep]
        ref_extra = {name: v[rkeep] for name, v in ref_extra.items()}
        ref_frame = raw.reference.frame or frame
        del raw  # the raw streams are freed once no longer needed (unless the caller holds them)
        frozen_raw, frozen_runs, long_constant = quality.find_frozen(pose_t, pos_src, ~missing, max_s=freeze_max)

        bar.advance()
        # -- frame ------------------------------------------------------------------------
        pos = frames.position_to_paper(frame, pos_src)
        quat = frames.quaternion_to_paper(frame, quat_src) if orientation else None
        del pos_src, quat_src
        if ref_frame not in frames.FRAMES:
            raise LogFormatError(path, f"reference is in an unknown frame {ref_frame!r}")
        ref = frames.position_to_paper(ref_frame, ref_src)
        ref_extra = {name: frames.position_to_paper(ref_frame, v) for name, v in ref_extra.items()}

        bar.advance()
        # -- outliers, rate ------------------------------------------------------------
        present = ~missing & ~frozen_raw
        if present.sum() < 2:
            raise LogFormatError(path, f"pose stream has {int(present.sum())} frame(s) with a position; at least 2 are needed")
        period_ns = quality.nominal_period_ns(pose_t[present])  # logs that drop occluded frames agree
        outlier_raw, shifts = quality.find_outliers(
            pose_t, pos, present, v_max=v_max, tolerance=outlier_tolerance
        )
        good = present & ~outlier_raw
        rate_changes = quality.rate_changes(pose_t, period_ns, window=max(10, int(round(1e9 / period_ns))))
        mocap_rate = 1e9 / period_ns
        grid_rate = float(rate) if rate is not None else mocap_rate

        bar.advance()
        # -- grid ------------------------------------------------------------------------
        tg, gp, gq, valid, interp, gaps = _grid(_pick(pose_t, good), _pick(pos, good),
                                                None if quat is None else _pick(quat, good),
                                                grid_rate, period_ns, gap_max, reuse=True)
        del pos, quat
        dt = 1.0 / grid_rate
        # the velocity first, while the fewest other grid arrays are held
        vel = estimate_velocity(gp, dt, method=velocity, R=kf_r, Q=kf_q, runs=_valid_runs(valid),
                                measured=valid & ~interp)
        t0 = int(tg[0])
        outlier = _on_grid(pose_t[outlier_raw], t0, grid_rate, tg.size)
        frozen = _on_grid(pose_t[frozen_raw], t0, grid_rate, tg.size)
        at_frame_rate = abs(grid_rate * period_ns / 1e9 - 1.0) < 1e-3
        hold_at = _frame_times(pose_t, tg, period_ns) if at_frame_rate else tg
        gref, n_before = _zero_order_hold(ref_t, ref, hold_at)
        gref_extra = {name: _zero_order_hold(ref_t, v, hold_at)[0] for name, v in ref_extra.items()}
        del hold_at
        if n_before:
            warnings.append(
                f"the first reference message comes {(ref_t[0] - t0) / 1e9:.3f} s after the first pose frame; "
                f"its value is held backwards over the first {n_before} sample(s)"
            )
        warnings += _findings(rate_changes, outlier_raw, shifts, t0)
        warnings += _frozen_findings(frozen_runs, long_constant, t0)

        bar.advance()
        # -- segments, velocity -------------------------------------------------------------
        seg = segment(
            gp, gref, valid, dt,
            altitude_min=altitude_min, settle_s=settle_s, landing_margin_s=landing_margin_s, min_length_s=min_segment,
        )
        kept_line, kept = kept_summary(seg, valid, interp, dt, gap_max, min_segment)
        if not seg.phases:
            raise LogFormatError(
                path,
                f"the drone is never airborne (altitude never above {altitude_min:g} m in the paper frame, z down, "
                f"after the {frame!r} -> ned transform); check --frame",
            )
        if not seg.segments:
            raise LogFormatError(
                path, f"no airborne stretch without a long gap lasts min_segment = {min_segment:g} s: {kept_line}"
            )
        if kept["bridged"] or kept["splitting"] or seg.dropped:
            warnings.append(kept_line)
        warnings += list(seg.warnings)

        bar.advance()

        metadata = {
            "source": str(path),
            "sha256": origin.pop("sha256"),
            "format": origin.pop("format"),
            "sysid_version": __version__,
            **origin,
            "reader_options": dict(reader_options or {}),
            "frame": {
                "source": frame,
                "declared": declared,
                "target": "ned",
                "matrix": frames.rotation(frame).tolist(),
                "rule": "p_paper = M p_src; R_paper = M R_src M^T",
            },
            "time_source": time_source,
            "t0_ns": t0,
            "rate_hz": grid_rate,
            "mocap_rate_hz": mocap_rate,
            "rate_source": "--rate" if rate is not None else "estimated from the frame times",
            "n_frames": int(pose_t.size),
            "n_missing_frames": int(missing.sum()),
            "n_reference_messages": int(ref_t.size),
            "orientation": orientation,
            "reference_channels": ["position", *ref_extra],
            "gaps": [g.to_dict(t0) for g in gaps],
            "quality": {
                "duplicate_timestamps": n_dup,
                "duplicate_policy": "drop" if drop_duplicates else "error",
                "backwards_timestamps": 0,
                "reference_duplicate_timestamps": n_ref_dup,
                "rate_changes": [
                    {"start_s": (r["start_ns"] - t0) / 1e9, "end_s": (r["end_ns"] - t0) / 1e9, "rate_hz": r["rate_hz"]}
                    for r in rate_changes
                ],
                "outliers": {
                    "count": int(outlier_raw.sum()),
                    "grid_indices": np.flatnonzero(outlier).tolist(),
                    "v_max": v_max,
                    "tolerance_m": outlier_tolerance,
                },
                "level_shifts": [{"t_s": (s["t_ns"] - t0) / 1e9, "jump_m": s["jump_m"]} for s in shifts],
                "frozen": {
                    "runs": len(frozen_runs),
                    "frames": int(frozen_raw.sum()),
                    "longest_s": max((r.length_s for r in frozen_runs), default=0.0),
                    "at_s": [(r.start_ns - t0) / 1e9 for r in frozen_runs],
                    "n_frames": [r.n_frames for r in frozen_runs],
                    "grid_samples": int(frozen.sum()),
                    "max_s": freeze_max,
                    "rule": "runs of bit-identical positions with fewer than 1e-3 such runs expected from the "
                            "stream's own repeat statistics (sysid.data.quality.find_frozen); treated as missing frames",
                },
                "n_interpolated": int(interp.sum()),
                "n_invalid": int((~valid).sum()),
                "measured": {
                    "rule": "valid and not interpolated: a sample of a bridged gap holds an interpolated "
                            "position, not a measurement, and identification and validation treat it as missing",
                    "n_unmeasured_in_segments": kept["unmeasured"],
                    "unmeasured_s_in_segments": kept["unmeasured"] * dt,
                    "bridged_gaps_in_segments": kept["bridged"],
                },
            },
            "segmentation": dict(
                seg.to_dict(dt),
                summary=kept_line,
                altitude_min=altitude_min,
                settle_s=settle_s,
                landing_margin_s=landing_margin_s,
                min_segment_s=min_segment,
            ),
            "segments": [{"name": s.name, "start": s.start, "stop": s.stop, "axes": list(s.axes)} for s in seg.segments],
            "velocity": {
                "method": velocity,
                "model": "constant velocity per axis, position measured (erg.estimator)",
                "R": _jsonable(kf_r),
                "Q": _jsonable(kf_q),
                "R_unit": "m^2 (position measurement variance)",
                "Q_unit": "m^2/s^3 (white-acceleration intensity, discretised exactly over dt)",
                "measurements": "valid samples not interpolated; estimated separately on each valid stretch",
            },
            "gap_interpolate_max_s": gap_max,
            "reader_warnings": reader_warnings,
            "warnings": warnings,
        }
        return Dataset(
            dt=dt,
            t=(tg - t0) / 1e9,
            position=gp,
            quaternion=gq,
            reference=gref,
            velocity=vel,
            valid=valid,
            interpolated=interp,
            outlier=outlier,
            segments=seg.segments,
            metadata=metadata,
            reference_velocity=gref_extra.get("velocity"),
            reference_acceleration=gref_extra.get("acceleration"),
            frozen=frozen,
        )


class _HandedOver:
    """A RawLog handed to :func:`ingest_raw` by a caller that keeps no reference to it,
    so that its streams are freed as soon as ingestion no longer needs them."""

    __slots__ = ("raw",)

    def __init__(self, raw: RawLog):
        self.raw = raw


def _pose_origin(pose) -> dict:
    """``pose_field`` and ``pose_frames`` (TF parent and child frame ids) entries, when the reader set them."""
    out = {}
    if pose.field is not None:
        out["pose_field"] = pose.field
    if pose.parent_frame is not None or pose.child_frame is not None:
        out["pose_frames"] = {"parent": pose.parent_frame, "child": pose.child_frame}
    return out


def _findings(rate_changes, outlier_raw, shifts, t0) -> list[str]:
    """One warning line per kind of tolerated quality finding (details are in the metadata)."""
    out = []
    for r in rate_changes:
        out.append(
            f"mocap rate is {r['rate_hz']:.1f} Hz from t = {(r['start_ns'] - t0) / 1e9:.2f} s "
            f"to {(r['end_ns'] - t0) / 1e9:.2f} s"
        )
    if outlier_raw.any():
        out.append(f"flagged {int(outlier_raw.sum())} outlier frame(s) (jumps faster than possible); treated as missing")
    for s in shifts:
        out.append(f"position jumps by {s['jump_m']:.3f} m at t = {(s['t_ns'] - t0) / 1e9:.2f} s and stays there")
    return out


def kept_summary(seg, valid, interp, dt: float, gap_max: float, min_segment: float) -> tuple[str, dict]:
    """The one line that says how much of a flight was kept and why, and its counts.

    Counts, inside the airborne phases: the gaps bridged inside kept segments
    (``bridged``) and their unmeasured samples (``unmeasured``), the gaps longer than
    ``gap_max`` that split the flight (``splitting``, ``longest_s``), and the pieces
    dropped as shorter than ``min_segment``.  The line names the options by their
    flags, ``--gap-max`` and ``--min-segment``.
    """
    from sysid.data.segmentation import runs

    n = valid.size
    in_kept = np.zeros(n, dtype=bool)
    for s in seg.segments:
        in_kept[s.start : s.stop] = True
    in_air = np.zeros(n, dtype=bool)
    for a, b in seg.phases:
        in_air[a:b] = True
    bridged = runs(interp & in_kept)
    splitting = runs(~valid & in_air)
    unmeasured = int(np.count_nonzero(interp & in_kept))
    longest = max((b - a for a, b in splitting), default=0) * dt
    dropped_s = sum(b - a for a, b in seg.dropped) * dt
    air, kept = seg.airborne_s(dt), seg.kept_s(dt)
    share = f" ({100 * kept / air:.0f} %)" if air > 0 else ""
    parts = [f"kept {kept:.1f} s of {air:.1f} s airborne{share} in {len(seg.segments)} segment(s)"]
    if bridged:
        parts.append(f"{len(bridged)} gap(s) of at most --gap-max = {gap_max:g} s bridged inside them "
                     f"({unmeasured * dt:.2f} s of position missing, treated as missing output)")
    if splitting:
        parts.append(f"{len(splitting)} gap(s) longer than --gap-max = {gap_max:g} s (longest {longest:.2f} s) "
                     "split the flight")
    if seg.dropped:
        parts.append(f"{len(seg.dropped)} piece(s) ({dropped_s:.1f} s) shorter than --min-segment = "
                     f"{min_segment:g} s dropped")
    return "; ".join(parts), {"bridged": len(bridged), "splitting": len(splitting), "unmeasured": unmeasured,
                              "longest_s": longest, "dropped_s": dropped_s}


def _pick(x, mask):
    """``x[mask]``, without a copy when ``mask`` (n,) selects everything."""
    return x if mask.all() else x[mask]


def _on_grid(t_ns, t0, rate, n):
    """Mask (n,) of the grid samples nearest to frame times ``t_ns`` [ns]."""
    mask = np.zeros(n, dtype=bool)
    if t_ns.size:
        k = np.rint((t_ns - t0) * rate / 1e9).astype(np.int64)
        mask[k[(k >= 0) & (k < n)]] = True
    return mask


def _frozen_findings(runs, long_constant, t0) -> list[str]:
    """Warning lines for frozen runs (treated as missing) and long constant stretches (kept)."""
    out = []
    if runs:
        out.append(
            f"{len(runs)} frozen run(s) of the mocap ({sum(r.n_frames for r in runs)} frame(s), longest "
            f"{max(r.length_s for r in runs):.3f} s): the last position repeated bit for bit; treated as missing"
        )
    for r in long_constant:
        out.append(
            f"position is bit-identical for {r.length_s:.2f} s from t = {(r.start_ns - t0) / 1e9:.2f} s: "
            "a body at rest or lost tracking; kept (longer than --freeze-max)"
        )
    return out


_BLOCK = 1 << 16
"""Grid samples interpolated per block by :func:`_grid` (bounds its temporaries)."""


def _grid(t_ns, pos, quat, rate, period_ns, gap_max, *, reuse=False):
    """Resample good frames (m,) onto a uniform grid from the first to the last frame.

    Grid sample k lies between frames ``i0 <= i1 = i0 + 1`` (clipped at the last frame)
    and is ``p[i0] + w (p[i1] - p[i0])``; the attitude is the normalised linear blend of
    the two quaternions, the second sign-flipped onto the first's hemisphere.  A grid
    time equal to a frame time has ``w = 0``, i.e. that frame (``-0.0`` read as ``0.0``).
    ``quat`` None (position-only pose): the grid attitude is all NaN.  The grid is
    filled block by block; every sample depends on its own neighbours only, and a
    block whose frames are consecutive reads them as slices (no gather), with the same
    arithmetic.  ``reuse``: the caller hands ``pos`` and ``quat`` over; when the grid
    times are the frame times one for one (a log without jitter or gaps), the grid is
    computed in place in them (the same values) instead of in new arrays.
    """
    t0, t1 = int(t_ns[0]), int(t_ns[-1])
    n = int(np.floor((t1 - t0) * rate / 1e9 + 1e-9)) + 1
    tg = t0 + np.rint(np.arange(n) * (1e9 / rate)).astype(np.int64)
    tg = tg[tg <= t1]
    gaps = quality.find_gaps(t_ns, period_ns, gap_max)
    m, last = tg.size, t_ns.size - 1
    if reuse and m == t_ns.size and np.array_equal(tg, t_ns):  # every block exact, rows i0 = k
        pos += 0.0  # as p[i0] + 0 (p[i1] - p[i0]) below (-0.0 -> 0.0)
        if quat is not None:
            for a in range(0, m, _BLOCK):
                gb = quat[a : a + _BLOCK]
                gb += 0.0
                _normalize(gb)
        gq = np.full((m, 4), np.nan) if quat is None else quat
        return tg, pos, gq, np.ones(m, dtype=bool), np.zeros(m, dtype=bool), gaps
    gp = np.empty((m, 3), order="F")
    gq = np.full((m, 4), np.nan, order="F") if quat is None else np.empty((m, 4), order="F")
    valid = np.empty(m, dtype=bool)
    interp = np.empty(m, dtype=bool)
    for a in range(0, m, _BLOCK):
        blk = slice(a, a + _BLOCK)
        tb = tg[blk]
        i0 = np.searchsorted(t_ns, tb, side="right") - 1  # >= 0: tg[0] = t_ns[0] and tg <= t1
        lo, hi = int(i0[0]), int(i0[-1]) + 1
        if hi <= last and bool(np.all(np.diff(i0) == 1)):  # consecutive, each with a successor: slices
            pick0, pick1 = slice(lo, hi), slice(lo + 1, hi + 1)
        else:
            pick0, pick1 = i0, np.minimum(i0 + 1, last)
        t_a, t_b = t_ns[pick0], t_ns[pick1]
        exact = t_a == tb
        span = (t_b - t_a).astype(float)
        span[exact] = 0.0  # an exact sample lies in no interval (w = 0, not in a gap)
        w = (tb - t_a) / np.where(span > 0, span, 1.0)
        p0 = pos[pick0]
        out = gp[blk]
        np.subtract(pos[pick1], p0, out=out)
        out *= w[:, None]
        out += p0
        out += 0.0  # -0.0 -> 0.0, as where w = 0 (a -0.0 product plus a -0.0 frame would stay -0.0)
        in_gap = span > 1.5 * period_ns
        long_gap = in_gap & (span / 1e9 > gap_max + 1e-12)
        valid[blk] = ~long_gap
        interp[blk] = in_gap & ~long_gap
        out[long_gap] = np.nan
        if quat is None:
            continue
        q0, q1 = quat[pick0], quat[pick1]
        flip = np.where(_row_dot(q0, q1) < 0, -1.0, 1.0)
        gb = gq[blk]
        np.multiply(q1, flip[:, None], out=gb)
        gb -= q0
        gb *= w[:, None]
        gb += q0
        gb += 0.0
        _normalize(gb)
        gb[long_gap] = np.nan
    return tg, gp, gq, valid, interp, gaps


def _row_dot(a, b):
    """Row-wise dot products of ``a`` and ``b`` (n, k), summed in column order: the same bits
    whatever the arrays' memory layout (``einsum`` picks its order from the layout)."""
    s = a[:, 0] * b[:, 0]
    for j in range(1, a.shape[1]):
        s += a[:, j] * b[:, j]
    return s


def _normalize(q):
    """Rows of ``q`` (n, 4) divided by their norms, in place."""
    q /= np.sqrt(_row_dot(q, q))[:, None]


def _frame_times(frame_t, tg, period_ns):
    """For each grid time, the time of the mocap frame it stands for (nearest, within half a period).

    The reference of grid sample k is the one in force when its frame was taken,
    so logs that store the reference per frame (CSV) and logs that store the
    published messages (MCAP, bags) give the same dataset.  Grid times with no
    frame nearby (inside gaps of absent frames) keep their own time.
    """
    out = np.empty_like(tg)
    for a in range(0, tg.size, _BLOCK):
        tb = tg[a : a + _BLOCK]
        j = np.clip(np.searchsorted(frame_t, tb), 1, frame_t.size - 1)
        before, after = frame_t[j - 1], frame_t[j]
        nearest = np.where(tb - before <= after - tb, before, after)
        out[a : a + _BLOCK] = np.where(np.abs(nearest - tb) <= 0.5 * period_ns, nearest, tb)
    return out


def _zero_order_hold(ref_t, ref, tg):
    """Reference (m, 3) published at ``ref_t`` held onto grid times ``tg``; count of back-held samples.

    Filled block by block (bounds the index temporaries)."""
    out = np.empty((tg.size, *ref.shape[1:]), dtype=ref.dtype, order="F")  # columns contiguous (written as such)
    n_before = 0
    for a in range(0, tg.size, _BLOCK):
        k = np.searchsorted(ref_t, tg[a : a + _BLOCK], side="right") - 1
        n_before += int((k < 0).sum())
        out[a : a + _BLOCK] = ref[np.clip(k, 0, None)]
    return out, n_before


def _valid_runs(valid):
    from sysid.data.segmentation import runs

    return runs(valid)


def _jsonable(value):
    arr = np.asarray(value, dtype=float)
    return float(arr) if arr.ndim == 0 else arr.tolist()

