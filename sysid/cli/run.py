"""``sysid run PIPELINE [STAGE...]``: run the stale stages of a pipeline."""

from __future__ import annotations

import time

from sysid.pipeline import engine, summary
from sysid.pipeline.executors import EXECUTORS, ExecutorOptions
from sysid.pipeline.spec import load_pipeline


def register(sub) -> None:
    p = sub.add_parser(
        "run",
        help="run a pipeline file, re-running only stale stages",
        description="Run the stages of a pipeline file (ingest, identify, validate, synthesize, bundle, "
        "scenarios). A stage runs only when the content of its inputs, its parameters or the package "
        "version changed (tracked by doit with content hashes).",
    )
    p.add_argument("pipeline", help="pipeline TOML file, e.g. pipelines/paper.toml")
    p.add_argument("stages", nargs="*", metavar="STAGE", help="stages or tasks to bring up to date (default: all)")
    p.add_argument("--force", action="store_true", help="re-run the selected stages even when fresh")
    p.add_argument("--dry-run", action="store_true", help="list what would run and why; run nothing")
    p.add_argument("--jobs", "-j", type=int, default=1, help="stages to run in parallel (processes)")
    p.add_argument("--build-dir", default="build",
                   help="artifact root: new, empty or sysid's own, never the working directory (default: build)")
    p.add_argument("--executor", choices=EXECUTORS, default="local",
                   help="where stale stages run: this process, or a Dask cluster (default: local)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="Dask scheduler to use (default: start a LocalCluster for the run)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of the LocalCluster, and stages run at once (default: 2)")
    p.add_argument("-v", "--verbose", action="count", default=1, help="more output (stage commands' own output)")
    p.add_argument("-q", "--quiet", action="store_true", help="only errors")
    p.set_defaults(func=run, extra_positionals="stages")


def run(args) -> int:
    spec = load_pipeline(args.pipeline)
    verbosity = 0 if args.quiet else args.verbose
    engine.check_build_dir(spec, args.build_dir)  # a user's directory is refused before anything is said or run
    statuses = engine.status(spec, args.build_dir)
    stages = engine.plan(spec, args.build_dir)
    selected = {s.name for s in engine.select(stages, args.stages)}
    if not args.dry_run:  # and so is one the run cannot write in, or a stage's artifact edited by hand
        engine.check_stage_dirs(spec, args.build_dir, args.stages, args.force)
    if args.dry_run:
        for st in statuses:
            if st.name in selected:
                state = "edited" if st.state == "edited" else (
                    "run" if (st.state != "fresh" or args.force) else "fresh")
                why = "; ".join(st.reasons) if st.reasons else ("--force" if args.force else "")
                print(f"{state:<6} {st.name:<24} {why}")
        return 0
    if verbosity:
        stale = [s for s in statuses if s.name in selected and (s.state != "fresh" or args.force)]
        fresh = len(selected) - len(stale)
        print(f"pipeline {spec.name} ({engine.build_dir(spec, args.build_dir)}): "
              f"{len(stale)} of {len(selected)} stage(s) to run" + (f", {fresh} fresh" if fresh else ""))
    t0 = time.perf_counter()
    try:
        rc = engine.run(spec, args.stages, build_root=args.build_dir, force=args.force, jobs=args.jobs,
                        verbosity=verbosity,
                        executor=ExecutorOptions(args.executor, args.scheduler, args.workers))
    except KeyboardInterrupt:
        return _interrupted(spec, args, selected)
    if rc != 0:
        print(f"sysid run: pipeline {spec.name} stopped; fix the problem above and run again")
        return rc
    if verbosity:
        if stale:
            print(f"done in {time.perf_counter() - t0:.1f} s")
        after = {st.name: st.state for st in engine.status(spec, args.build_dir)}
        print(summary.render(spec, args.build_dir, states=after))
    return 0


def _interrupted(spec, args, selected) -> int:
    """Ctrl-C: say what finished and what the next run redoes; exit code 130."""
    import sys

    try:
        after = {st.name: st.state for st in engine.status(spec, args.build_dir) if st.name in selected}
    except Exception:  # the database may be mid-write; the next run sorts it out
        after = {}
    done = [n for n, state in after.items() if state == "fresh"]
    redo = [n for n, state in after.items() if state != "fresh"]
    print(f"sysid run: interrupted; up to date: {', '.join(done) or 'nothing'}; "
          f"re-run next time: {', '.join(redo) or 'nothing'}", file=sys.stderr)
    return 130
