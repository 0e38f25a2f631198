"""``sysid ingest``: flight logs -> datasets; ``sysid ingest --list LOG`` shows what a log holds.

Output layout: with one log, ``--out DIR`` is the dataset directory itself;
with several logs, each dataset goes to ``DIR/<log stem>/`` (the stem is the
file name without its suffix, or the directory name of a ROS 2 bag; when two
stems coincide, e.g. ``f.mcap`` and ``f.bag``, the full file names are used).  Every log
is ingested before anything is written, and ``DIR`` appears complete or not at
all.  An existing ``DIR`` is replaced only if it holds earlier ``sysid ingest``
output; an input log is never overwritten.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from sysid.errors import InputError
from sysid.data.logs import registry
from sysid.progress import add_verbosity_arguments, sink_for, verbosity_of


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "ingest",
        help="read mocap flight logs into clean, segmented datasets",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("logs", nargs="+", metavar="LOG", help="log file(s) or ROS 2 bag directories")
    p.add_argument("--out", metavar="DIR", help="dataset directory (several logs: one subdirectory per log)")
    p.add_argument("--list", action="store_true", help="print the topics/columns of each LOG and exit")
    p.add_argument("--format", dest="fmt", metavar="F", help=f"log format: {', '.join(registry.FORMATS)} (default: detect)")
    p.add_argument("--pose-topic", metavar="T", help="topic (or column group) of the pose")
    p.add_argument("--ref-topic", metavar="T", help="topic (or column group) of the reference")
    p.add_argument("--rate", type=float, metavar="HZ", help="grid rate [Hz] (default: the mocap rate)")
    p.add_argument("--frame", metavar="F", help="source frame: enu, nwu, motive-yup, ned (default: the log's)")
    p.add_argument("--time-source", default="header", metavar="S", help="header (message stamps, default) or log")
    p.add_argument("--rigid-body", metavar="NAME", help="rigid body to read (Motive, mocap4r2 RigidBodies)")
    p.add_argument("--columns", metavar="K=V,...", help="CSV column mapping, e.g. t=time,px=x")
    p.add_argument("--ref-field", metavar="PATH", help="field path of the reference in other message types")
    p.add_argument("--ref-velocity-field", metavar="PATH",
                   help="field path of the reference velocity (feed-forward), e.g. points.0.velocities.0.linear")
    p.add_argument("--ref-acceleration-field", metavar="PATH", help="field path of the reference acceleration")
    p.add_argument("--reference", metavar="FILE", help="side reference CSV of a Motive export")
    p.add_argument("--pose-field", metavar="PATH",
                   help="field path of the pose in other message types, e.g. poses.0 or poses[name=cf1].pose")
    p.add_argument("--child-frame", metavar="NAME", help="child frame of the body on /tf (TFMessage)")
    p.add_argument("--time-unit", metavar="U", help="unit of a CSV time column: s, ms, us, ns (default: detected)")
    p.add_argument("--velocity", default="smoother", metavar="M", help="smoother (RTS, default) or filter")
    p.add_argument("--kf-r", type=float, default=1e-6, metavar="R", help="KF position variance [m^2] (1e-6)")
    p.add_argument("--kf-q", type=float, default=0.01, metavar="Q", help="KF acceleration intensity [m^2/s^3] (0.01)")
    p.add_argument("--gap-max", type=float, default=0.05, metavar="S", help="longest gap interpolated [s] (0.05)")
    p.add_argument("--min-segment", type=float, default=3.0, metavar="S", help="shortest segment kept [s] (3)")
    p.add_argument("--freeze-max", type=float, default=1.0, metavar="S",
                   help="longest run of frozen mocap frames (repeated bit for bit) treated as missing [s] (1; 0: off)")
    p.add_argument("--drop-duplicates", action="store_true", help="drop frames with a repeated timestamp (default: error)")
    add_verbosity_arguments(p)
    p.set_defaults(func=run)


def parse_columns(text: str | None) -> dict | None:
    """``"k=v,k2=v2"`` -> ``{"k": "v", "k2": "v2"}``."""
    if text is None:
        return None
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise InputError("--columns", f"expected KEY=COLUMN pairs separated by commas, got {item!r}")
        out[key.strip()] = value.strip()
    return out


def run(args) -> int:
    reader_options = {
        "rigid_body": args.rigid_body,
        "columns": parse_columns(args.columns),
        "ref_field": args.ref_field,
        "ref_velocity_field": args.ref_velocity_field,
        "ref_acceleration_field": args.ref_acceleration_field,
        "reference": args.reference,
        "pose_field": args.pose_field,
        "child_frame": args.child_frame,
        "time_unit": args.time_unit,
    }
    if args.list:
        for log in args.logs:
            _print_channels(log, args.fmt, reader_options, {"pose": args.pose_topic, "reference": args.ref_topic})
        return 0
    if not args.out:
        raise InputError("--out", "required (the dataset directory to write), unless --list")
    from sysid.data.ingest import ingest

    out = Path(args.out)
    names = [_stem(p) for p in args.logs]
    if len(set(names)) != len(names):
        names = [Path(p).name for p in args.logs]
    if len(set(names)) != len(names):
        raise InputError("--out", f"logs share a name ({', '.join(names)}); ingest them into separate --out directories")
    _check_out(out, args.logs)
    for name in ("gap_max", "min_segment", "kf_r", "kf_q"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            raise InputError("--" + name.replace("_", "-"), f"must be a positive number, got {value!r}")
    datasets = ingest(
        list(args.logs),
        fmt=args.fmt,
        pose_topic=args.pose_topic,
        ref_topic=args.ref_topic,
        frame=args.frame,
        rate=args.rate,
        time_source=args.time_source,
        **reader_options,
        velocity=args.velocity,
        kf_R=args.kf_r,
        kf_Q=args.kf_q,
        gap_interpolate_max=args.gap_max,
        min_segment_s=args.min_segment,
        freeze_max=args.freeze_max,
        drop_duplicates=args.drop_duplicates,
        progress=sink_for(verbosity_of(args)),
    )
    for ds in datasets:
        for w in ds.metadata.get("warnings", []):
            print(f"sysid ingest: warning: {ds.metadata['source']}: {w}", file=sys.stderr)
    if len(datasets) == 1:
        datasets[0].save(out)
        targets = [out]
    else:
        from sysid.atomic import atomic_dir

        with atomic_dir(out) as tmp:
            for name, ds in zip(names, datasets):
                ds.save(tmp / name)
        targets = [out / n for n in names]
    for target, ds in zip(targets, datasets):
        segs = ", ".join(f"{s.name}[{''.join(s.axes) or '-'}] {len(s) * ds.dt:.1f} s" for s in ds.segments)
        print(
            f"{target}: {ds.t.size} samples at {1 / ds.dt:.2f} Hz, {len(ds.metadata['gaps'])} gap(s), "
            f"{_frozen_summary(ds.metadata['quality']['frozen'])}, {_channels_summary(ds)}segments: {segs}"
        )
    return 0


def _frozen_summary(frozen: dict) -> str:
    if not frozen["runs"]:
        return "0 frozen run(s)"
    return f"{frozen['runs']} frozen run(s) ({frozen['frames']} frames, longest {frozen['longest_s']:.3f} s)"


def _channels_summary(ds) -> str:
    """``position only, `` / ``reference velocity, `` notes (nothing for a plain pose and position reference)."""
    notes = []
    if not ds.metadata.get("orientation", True):
        notes.append("position-only pose")
    extra = [c for c in ds.metadata.get("reference_channels", ["position"]) if c != "position"]
    if extra:
        notes.append("reference " + " + ".join(["position", *extra]))
    return "".join(n + ", " for n in notes)


def _print_channels(log: str, fmt: str | None, reader_options: dict, chosen: dict) -> None:
    """Table of the channels of ``log``; ``chosen`` = topics forced by --pose-topic / --ref-topic."""
    from sysid.data.ingest import list_channels, list_notes

    fmt, channels = list_channels(log, fmt=fmt, **reader_options)
    notes = list_notes(log, fmt=fmt, **reader_options)
    roles = {c.name: c.role for c in channels}
    for role, topic in chosen.items():
        if topic is not None and any(name.startswith(topic + "[") for name in roles):
            continue  # a TF topic: the role is on the child frame picked (--child-frame)
        if topic is not None:
            roles = {name: ("" if r == role else r) for name, r in roles.items()}
            if topic in roles:
                roles[topic] = role
    rows = [("TOPIC/COLUMN", "TYPE", "COUNT", "RATE_HZ", "PICKED", "CARRIES")]
    for c in channels:
        rate = "-" if not math.isfinite(c.rate_hz) else f"{c.rate_hz:.2f}"
        role = roles[c.name]
        carries = ",".join(c.carries) if role and c.carries else "-"
        if role and role != c.role:  # re-assigned by a topic flag: what its type carries
            carries = ",".join(_carries(c, role))
        rows.append((c.name, c.type_name, str(c.count), rate, role or "-", carries))
    widths = [max(len(r[i]) for r in rows) for i in range(6)]
    print(f"{log} ({fmt}):")
    for r in rows:
        print("  " + "  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip())
    for line in notes:
        print("  " + line)


def _carries(channel, role: str) -> tuple[str, ...]:
    from sysid.data.logs import rosmsg, setpoint

    if role == "reference":
        return setpoint.carries(channel.type_name)
    return ("position", "orientation") if rosmsg.has_orientation(channel.type_name) else ("position",)


def _stem(log: str) -> str:
    p = Path(log)
    return p.name if p.is_dir() else p.stem


def _check_out(out: Path, logs: list[str]) -> None:
    """Refuse an ``--out`` that would overwrite an input or a directory not made by ingest."""
    res = out.resolve()
    for log in logs:
        lp = Path(log).resolve()
        if res == lp or res in lp.parents or lp in res.parents:
            raise InputError(str(out), f"--out overlaps the input log {log}; choose another directory")
    if not out.exists():
        return
    if not out.is_dir():
        raise InputError(str(out), "--out exists and is not a directory; refusing to overwrite it")
    children = list(out.iterdir())
    ours = (out / "dataset.json").is_file() or (
        children and all(c.is_dir() and (c / "dataset.json").is_file() for c in children)
    )
    if children and not ours:
        raise InputError(str(out), "--out exists and is not a dataset directory; refusing to overwrite it")
