"""The exported C governor on an emulated Cortex-M4F and on the host, for the tests and the cost study.

- :func:`export` writes a bundle's ``sysid export-c`` directory (``bundle.h``, ``erg.h``, ``erg.c``);
- :func:`build` compiles it with the replay harness ``tests/helpers/c/erg_m4_main.c``: for the
  target (``arm-none-eabi-gcc``, Cortex-M4F hard float, the start-up ``erg_m4_start.S`` and the
  memory map ``erg_m4.ld`` of QEMU's ``mps2-an386``) or for the host (``cc -DERG_M4_HOST``);
- :func:`fly` flies :class:`erg.Governor` in closed loop on the bundle's linear model and records
  every call (steps, resets, geofence updates) as the harness's operations;
- :func:`run` replays them: the host program directly, the target one under
  ``qemu-system-arm -M mps2-an386 -icount shift=0`` (semihosting for ``ops.bin`` / ``out.bin``);
- :func:`scenarios` are the recorded flights of the tests and of ``benchmarks/m4_cost_study.py``:
  1 wall, 6 walls + 8 cylinders, the same on a 9-state model (observer), updates in flight
  (applied, pending, refused) and a moving obstacle.

Instruction counts: with ``-icount shift=0`` QEMU's virtual clock advances 1 ns per guest
instruction, so SysTick (on the 25 MHz processor clock of the mps2 boards) ticks once every 40
instructions; the harness measures that ratio on a calibration loop and times every call in
SysTick ticks.  Imported as ``helpers.erg_m4`` by the tests and ``tests.helpers.erg_m4`` by the
benchmarks, so its imports within ``tests/helpers`` are relative.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import scipy.linalg

from erg import Governor
from sysid.deploy.export_c import export_dir
from sysid.deploy.inprocess import PAPER_WALL, certified_bundle, with_geofence

from .erg_c import STATUS_NAMES, STRICT, UPDATE_STATUSES, compile_c, compiler, lag_model
from .paper import PAPER_A, PAPER_B, PAPER_C, PAPER_D

GLUE = Path(__file__).resolve().parent / "c"
HARNESS = GLUE / "erg_m4_main.c"
START = GLUE / "erg_m4_start.S"
LINKER = GLUE / "erg_m4.ld"
M4F = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")
QEMU = ("-M", "mps2-an386", "-nographic", "-semihosting-config", "enable=on,target=native",
        "-icount", "shift=0")
OUT = 13
"""Doubles per output record of the harness (layout in erg_m4_main.c)."""
STEP, RESET, RESET_MEASURED, UPDATE = 0.0, 1.0, 2.0, 3.0
"""Operation codes of ops.bin."""
COLUMNS = ("code", "status", "v0", "v1", "v2", "last_delta", "step_fraction", "update_status", "cell",
           "evading", "m", "gov_status", "ticks")


def cross_tools() -> dict:
    """Paths of ``arm-none-eabi-gcc``, ``-size``, ``-objdump`` and ``qemu-system-arm`` (None: missing)."""
    names = ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-objdump", "qemu-system-arm")
    return {n: shutil.which(n) for n in names}


def missing() -> str | None:
    """Why the target cannot be built or run here (None: it can)."""
    gone = [n for n, p in cross_tools().items() if p is None]
    if gone:
        return (f"{', '.join(gone)} not installed (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi "
                "qemu-system-arm; required under CI)")
    return None


def _cache(workdir) -> Path:
    if workdir is None:
        workdir = Path(tempfile.gettempdir()) / f"erg-m4-{os.getuid() if hasattr(os, 'getuid') else 0}"
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    return workdir


def export(bundle, workdir=None) -> Path:
    """The ``sysid export-c`` directory of ``bundle`` (keyed by its header and the runtime's sources,
    so an edit of erg/c/erg.c is never tested through a stale copy: reused when present)."""
    from sysid.deploy.export_c import RUNTIME_DIR, RUNTIME_FILES, header_text

    key = hashlib.sha256(header_text(bundle).encode()
                         + b"".join((RUNTIME_DIR / name).read_bytes() for name in RUNTIME_FILES)).hexdigest()[:16]
    out = _cache(workdir) / f"export-{key}"
    if not (out / "bundle.h").exists():
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
        export_dir(tmp / "c", bundle)
        try:
            os.replace(tmp / "c", out)  # whole, or not at all: other processes may be reading it
        except OSError:  # written meanwhile by another process
            pass
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def build(exported, real: str = "double", target: str = "m4", *, workdir=None, flags=(), opt: str = "-O2") -> Path:
    """Compile the exported governor with the replay harness.

    Each translation unit as the compiler driver compiles it (``-c``), through the on-disk compile
    cache (:func:`helpers.erg_c.compile_c`), then linked: the runtime ``erg.c`` from a copy beside
    ``erg.h`` alone (it includes nothing else), so its object is one per (target, real, flags) for
    every bundle; the harness with the bundle's ``bundle.h``.  The same objects and program as one
    ``cc ... START erg.c erg_m4_main.c -o ...`` (each unit is compiled alone there too).

    Parameters
    ----------
    exported : directory written by :func:`export`
    real : 'double' or 'float' (``-DERG_REAL``)
    target : 'm4' (arm-none-eabi-gcc, Cortex-M4F hard float, an ELF for mps2-an386) or 'host' (cc)
    flags : extra compiler flags of every unit
    opt : optimisation level

    Returns
    -------
    Path of the program (``<build dir>/erg-m4.elf`` or ``<build dir>/erg-host``), compiled with
    ``-std=c99 -Wall -Wextra -Werror -pedantic``
    """
    exported = Path(exported)
    if target == "m4":
        cc = cross_tools()["arm-none-eabi-gcc"]
        if cc is None:
            raise RuntimeError(missing())
        cflags = [*STRICT, opt, *M4F, f"-DERG_REAL={real}", *flags]
        lflags = [*STRICT, opt, *M4F, "-nostartfiles", f"-T{LINKER}", "--specs=nosys.specs"]
        first = [START]
        name = "erg-m4.elf"
    elif target == "host":
        cc = compiler()
        cflags = [*STRICT, opt, f"-DERG_REAL={real}", "-DERG_M4_HOST", *flags]
        lflags = [*STRICT, opt]
        first = []
        name = "erg-host"
    else:
        raise ValueError(f"target must be 'm4' or 'host', not {target!r}")
    cache = _cache(workdir)
    runtime = _runtime_copy(exported, cache)
    objects = [compile_c([src], [*cflags, f"-I{exported}"], output="object", cc=cc, workdir=cache) for src in first]
    objects.append(compile_c([runtime / "erg.c"], [*cflags, f"-I{runtime}"], output="object", cc=cc, workdir=cache))
    objects.append(compile_c([HARNESS], [*cflags, f"-I{exported}"], output="object", cc=cc, workdir=cache))
    # the objects' cache entries are named by the hash of everything they were made from
    key = hashlib.sha256(repr((cc, lflags, [str(o) for o in objects])).encode() + LINKER.read_bytes()
                         ).hexdigest()[:16]
    out_dir = cache / f"build-{target}-{real}-{key}"
    out = out_dir / name
    if not out.exists():
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
        subprocess.run([cc, *lflags, *map(str, objects), "-o", str(tmp / name), "-lm"], cwd=tmp, check=True,
                       capture_output=True, text=True, timeout=600)
        try:
            os.replace(tmp, out_dir)
        except OSError:  # built meanwhile by another process
            shutil.rmtree(tmp, ignore_errors=True)
    return out


def _runtime_copy(exported: Path, cache: Path) -> Path:
    """``exported``'s ``erg.c`` and ``erg.h`` alone in a directory of the cache named by their bytes."""
    files = {f: (exported / f).read_bytes() for f in ("erg.c", "erg.h")}
    digest = hashlib.sha256(files["erg.c"] + b"\0" + files["erg.h"]).hexdigest()[:16]
    out = cache / f"runtime-{digest}"
    if not (out / "erg.h").exists():
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=cache))
        for f, data in files.items():
            (tmp / f).write_bytes(data)
        try:
            os.replace(tmp, out)  # whole, or not at all: other processes may be reading it
        except OSError:  # written meanwhile by another process
            shutil.rmtree(tmp, ignore_errors=True)
    return out


@dataclasses.dataclass(frozen=True)
class Replay:
    """What the harness wrote: one record per operation (k, :data:`OUT`; columns :data:`COLUMNS`)
    and the trailer: ops done, init code, instructions per SysTick tick, the painted-stack peak of
    the operations and of ``erg_init_full`` and the stack in use when it was painted (the harness's
    own frames) [bytes, from the stack's top], sizeof(erg_governor), SysTick ticks of
    ``erg_init_full`` (ticks and stack: target only, 0 on the host)."""

    records: np.ndarray
    ops_done: int
    init_code: int
    insns_per_tick: float
    stack_peak: int
    stack_base: int
    governor_bytes: int
    init_ticks: float
    init_stack_peak: int
    exit_code: int

    @property
    def instructions(self) -> np.ndarray:
        """Instructions of each call (target only: SysTick ticks x instructions per tick)."""
        return self.records[:, 12] * self.insns_per_tick

    @property
    def init_instructions(self) -> float:
        """Instructions of ``erg_init_full`` (target only)."""
        return self.init_ticks * self.insns_per_tick


def run(program, ops: np.ndarray, *, workdir=None, timeout: float = 600.0) -> Replay:
    """Replay ``ops`` (flat doubles, :func:`fly`) through a program of :func:`build` (the target
    one under QEMU) in a fresh directory; the records and the trailer it wrote."""
    program = Path(program)
    with tempfile.TemporaryDirectory(prefix="replay-", dir=_cache(workdir)) as tmp:
        np.ascontiguousarray(ops, dtype="<f8").tofile(Path(tmp) / "ops.bin")
        if program.suffix == ".elf":
            qemu = cross_tools()["qemu-system-arm"]
            if qemu is None:
                raise RuntimeError(missing())
            cmd = [qemu, *QEMU, "-kernel", str(program)]
        else:
            cmd = [str(program)]
        proc = subprocess.run(cmd, cwd=tmp, capture_output=True, timeout=timeout, stdin=subprocess.DEVNULL)
        raw = np.fromfile(Path(tmp) / "out.bin", dtype="<f8") if (Path(tmp) / "out.bin").exists() else np.zeros(0)
    if raw.size == 0 or raw.size % OUT:
        raise RuntimeError(f"{program.name}: no complete output (exit {proc.returncode}): "
                           f"{proc.stderr.decode(errors='replace')[-400:]}")
    out = raw.reshape(-1, OUT)
    trailer = out[-1]
    if trailer[0] != -1.0:
        raise RuntimeError(f"{program.name}: output without its trailer (exit {proc.returncode})")
    return Replay(records=out[:-1], ops_done=int(trailer[1]), init_code=int(trailer[2]),
                  insns_per_tick=float(trailer[3]), stack_peak=int(trailer[4]), stack_base=int(trailer[5]),
                  governor_bytes=int(trailer[6]), init_ticks=float(trailer[7]), init_stack_peak=int(trailer[8]),
                  exit_code=proc.returncode)


@dataclasses.dataclass(frozen=True)
class Flight:
    """A recorded closed-loop flight: the harness's operations and what :class:`erg.Governor` did.

    ``python`` (k, 5) per operation: code, status (step: index in STATUS_NAMES; update: index in
    UPDATE_STATUSES; reset: 0), v (3) after it."""

    name: str
    bundle: object
    ops: np.ndarray
    python: np.ndarray

    @property
    def steps(self) -> np.ndarray:
        """Mask of the step operations."""
        return self.python[:, 0] == STEP


def _update_op(walls, cylinders, tau) -> list:
    walls, cylinders = list(walls), list(cylinders)
    op = [UPDATE, len(walls), len(cylinders), float(tau)]
    op += [float(a) for w in walls for a in np.asarray(w[0], dtype=float).reshape(3)]
    op += [float(w[1]) for w in walls]
    op += [float(a) for c in cylinders for a in np.asarray(c[0], dtype=float).reshape(2)]
    op += [float(c[1]) for c in cylinders]
    op += [float(c[3]) if len(c) == 4 else 0.0 for c in cylinders]
    return op


def fly(name, bundle, *, p0, requests, steps: int, events=(), resets=(), noise: float = 1e-3,
        burst=(), seed: int = 0, dt: float = 1.0 / 120.0, jitter: float = 0.05) -> Flight:
    """Fly :class:`erg.Governor` on the bundle's linear model and record each call as a harness
    operation.  Each step lasts ``dt (1 + jitter U(-1, 1))`` (a flight loop's timestamps: the
    runtime's observer discretises again whenever ``dt`` changes), the plant discretised exactly over it.

    Parameters
    ----------
    requests : {step: p_des (3,)}, the request from that step on
    events : {step: (walls, cylinders, tau)} or {step: callable(p_true) -> (walls, cylinders, tau)},
        an update before that step (as :meth:`erg.Governor.update_geofence` takes them)
    resets : {step: v0 (3,) or None}, a reset before that step (None: from the next measurement)
    noise : std of the measurement noise [m, m/s]
    burst : steps whose measurement gets 0.3 m of extra noise (outside the certified set: held)
    """
    rng = np.random.default_rng(seed)
    n = bundle.n_states
    AB = np.block([[bundle.A, bundle.B], [np.zeros((3, n + 3))]])
    offset = np.asarray(bundle.offset, dtype=float)
    G = bundle.C @ bundle.E
    g0 = bundle.C @ bundle.e0 + offset[:3]
    v = np.linalg.solve(G, np.asarray(p0, dtype=float) - g0)
    x = bundle.E @ v + bundle.e0
    gov = Governor(bundle)
    ops, py = [RESET, *v], [[RESET, 0.0, np.nan, np.nan, np.nan]]
    gov.reset(v)
    requests, events, resets, burst = dict(requests), dict(events), dict(resets), set(burst)
    p_des = np.asarray(requests.get(0, p0), dtype=float)
    for k in range(steps):
        p_true = bundle.C @ x + offset[:3]
        if k in requests:
            p_des = np.asarray(requests[k], dtype=float)
        if k in resets:
            v0 = resets[k]
            gov.reset(None if v0 is None else np.asarray(v0, dtype=float))
            ops += [RESET_MEASURED] if v0 is None else [RESET, *np.asarray(v0, dtype=float)]
            py.append([RESET_MEASURED if v0 is None else RESET, 0.0, np.nan, np.nan, np.nan])
        if k in events:
            ev = events[k]
            walls, cyls, tau = ev(p_true) if callable(ev) else ev
            word = gov.update_geofence(walls=walls, cylinders=cyls, reaction_time=tau)
            ops += _update_op(walls, cyls, tau)
            py.append([UPDATE, UPDATE_STATUSES.index(word.split(":")[0]), np.nan, np.nan, np.nan])
        meas = np.concatenate([p_true, bundle.C @ (bundle.A @ x + bundle.B @ v)]) + offset
        meas = meas + noise * rng.standard_normal(6) + (0.3 * rng.standard_normal(6) if k in burst else 0.0)
        h = dt * (1.0 + jitter * float(rng.uniform(-1.0, 1.0)))
        v_new = gov.step(meas, p_des, h)
        ops += [STEP, *meas, *p_des, h]
        py.append([STEP, STATUS_NAMES.index(gov.diagnostics.status), *v_new])
        if np.all(np.isfinite(v_new)):
            v = v_new
        M = scipy.linalg.expm(AB * h)
        x = M[:n, :n] @ x + M[:n, n:] @ v
    return Flight(name, bundle, np.array(ops, dtype=float), np.array(py, dtype=float))


def nine_state_bundle(walls, cylinders):
    """The 9-state lag model ``[p; p_dot; a + K p]`` in a fixed, non-orthogonal random basis (so the
    runtime's observer predicts the unmeasured coordinates), on the given geofence."""
    from erg.bundle import equilibrium_of, state_map_of

    rng = np.random.default_rng(9)
    A, B, C, _ = lag_model(K=0.3, tau=0.1)
    Q, _ = np.linalg.qr(rng.standard_normal((9, 9)))
    T = Q @ np.diag(rng.uniform(0.5, 2.0, 9))
    Ti = np.linalg.inv(T)
    A, B, C = T @ A @ Ti, T @ B, C @ Ti
    base = certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=[], cylinders=[])
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((3, 12))]]) / 120.0)
    S, offset = state_map_of(A, C, np.zeros(3))
    E, e0 = equilibrium_of(A, B, C, None, np.zeros(3))
    b = dataclasses.replace(base, A=A, B=B, C=C, Ad=M[:9, :9], Bd=M[:9, 9:], S=S, offset=offset, E=E, e0=e0)
    return with_geofence(b, walls, cylinders)


def _moving_events(walls, steps, *, speed, start, radius=0.15, tau=0.1, every=12, dt=1.0 / 120.0):
    """An obstacle fix every ``every`` steps: it heads from ``start`` through the origin's
    neighbourhood at ``speed`` [m/s] for 3 m, the walls given again with each fix."""
    start = np.asarray(start, dtype=float)
    head = -start / np.linalg.norm(start)
    walls = [(w.c, w.d, w.name) for w in walls]
    return {k: (walls, [(start + head * speed * min(k * dt, 3.0 / speed), radius, "person", speed)], tau)
            for k in range(0, steps, every)}


SCENARIOS = ("1 wall", "6 walls + 8 cylinders", "9 states, 6 walls + 8 cylinders", "updates in flight",
             "moving obstacle")
"""The names of :func:`scenarios`' flights, in its order."""


def scenarios(steps: int = 480, names=None) -> dict:
    """The recorded flights (name -> :class:`Flight`), each ``steps`` long at 120 Hz; ``names``
    (some of :data:`SCENARIOS`; default all) the ones flown, in :data:`SCENARIOS`' order.

    - ``1 wall``: the paper's wall, requests across it and back, a reset from the measurement;
    - ``6 walls + 8 cylinders``: the box and pillars, requests behind pillars and outside the box,
      a noise burst (held steps);
    - ``9 states, 6 walls + 8 cylinders``: the same on the 9-state model (observer);
    - ``updates in flight``: the paper's wall with certified families; updates applied, pending
      (a pillar placed on the drone) and refused (a ceiling, a NaN normal);
    - ``moving obstacle``: the same bundle, an obstacle heading at the drone at 0.3 m/s, fixes every
      0.1 s with the wall given again.
    """
    from benchmarks.bench_erg import box_and_pillars
    from sysid.certification.families import with_families

    names = SCENARIOS if names is None else tuple(names)
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        raise ValueError(f"unknown flight {unknown[0]!r} (one of {', '.join(SCENARIOS)})")
    walls, cyls = box_and_pillars()
    q = steps // 4
    behind = [(-1.9, -0.1, -1.2), (1.8, 1.7, -1.0), (0.1, 1.9, -0.4), (-1.2, 1.5, -3.0)]

    @functools.cache
    def families():  # one bundle for both flights that use it
        return with_families(certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=(PAPER_WALL,)),
                             families=("wall/horizontal", "cylinder"))

    def one_wall():
        one = certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=[PAPER_WALL])
        return fly("1 wall", one, p0=[0.0, 0.0, -1.0], steps=steps, seed=1,
                   requests={0: [1.5, 1.5, -1.0], 2 * q: [-0.5, 0.2, -1.2], 3 * q: [2.0, 0.0, -1.0]},
                   resets={3 * q: None})

    def box():
        b = certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=walls, cylinders=cyls)
        return fly("6 walls + 8 cylinders", b, p0=[0.0, 0.0, -1.0], steps=steps, seed=2,
                   requests={i * q: p for i, p in enumerate(behind)}, burst=range(q + 10, q + 16))

    def nine():
        return fly("9 states, 6 walls + 8 cylinders", nine_state_bundle(walls, cyls), p0=[0.0, 0.0, -1.0],
                   steps=steps, seed=3, requests={i * q: p for i, p in enumerate(behind)})

    def updates():
        pillar = lambda p: ([], [((p[0] + 0.1, p[1]), 0.2, "pillar")], 0.0)  # noqa: E731 - on the drone: pending
        events = {10: ([((1.0, 1.0, 0.0), 1.0, "wall")], [((-0.6, 0.6), 0.045, "pipe")], 0.0),
                  q: pillar, q + 40: ([((0.0, 0.0, 1.0), 3.0, "ceiling")], [], 0.0),
                  2 * q: ([((1.0, np.nan, 0.0), 1.0, "bad")], [], 0.0),
                  3 * q: ([((1.0, 1.0, 0.0), 1.0, "wall"), ((-1.0, 0.0, 0.0), 2.5, "back")],
                          [((0.8, -0.6), 0.1, "post")], 0.1)}
        return fly("updates in flight", families(), p0=[0.0, 0.0, -1.0], steps=steps, seed=4,
                   requests={0: [0.6, 0.3, -1.0], 2 * q: [1.5, -1.5, -1.0]}, events=events)

    def moving():
        fam = families()
        return fly("moving obstacle", fam, p0=[0.0, 0.0, -1.0], steps=steps, seed=5,
                   requests={0: [0.3, 0.2, -1.0]},
                   events=_moving_events(fam.walls, steps, speed=0.3, start=(1.5, 0.3)))

    make = dict(zip(SCENARIOS, (one_wall, box, nine, updates, moving)))
    return {name: make[name]() for name in SCENARIOS if name in names}


ENTRY_POINTS = ("erg_step", "erg_update_geofence", "erg_reset", "erg_init_full")


def static_stack(exported, real: str = "double", *, workdir=None, opt: str = "-O2", flags=(),
                 std: str = "-std=c99") -> dict:
    """The stack bound of each entry point from the compiler: ``erg.c`` compiled for the Cortex-M4F
    with ``-fstack-usage -fcallgraph-info=su`` (and ``flags``, e.g. a firmware's ``-DERG_MAX_*``); the
    deepest call chain from it (sum of the frames).

    Returns
    -------
    dict: entry point -> {"bytes": the chain's sum, "chain": [functions], "external": sorted
    callees outside erg.c (libgcc's soft-float, libm, memcpy/memset: their frames are not counted;
    the painted-stack measurement includes them)}; raises if a frame is dynamic or the graph has a cycle
    """
    cc = cross_tools()["arm-none-eabi-gcc"]
    if cc is None:
        raise RuntimeError(missing())
    obj = compile_c([Path(exported) / "erg.c"], [std, *STRICT[1:], opt, *M4F, f"-DERG_REAL={real}", *flags,
                                                 "-fstack-usage", "-fcallgraph-info=su", f"-I{exported}"],
                    output="object", cc=cc, workdir=_cache(workdir))  # compiled once per distinct input
    text = obj.with_suffix(".ci").read_text()
    frames, calls, external = {}, {}, set()
    for title, label in re.findall(r'node: \{ title: "([^"]+)" label: "([^"]*)"', text):
        name = title.split(":")[-1]
        m = re.search(r"\\n(\d+) bytes \(([^)]*)\)", label)
        if m is None:
            external.add(name)
            continue
        if m.group(2) != "static":
            raise RuntimeError(f"{name}: a {m.group(2)} stack frame (no static bound)")
        frames[name] = int(m.group(1))
    for src, dst in re.findall(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', text):
        calls.setdefault(src.split(":")[-1], set()).add(dst.split(":")[-1])

    def deepest(f, path):
        if f in path:
            raise RuntimeError(f"recursion through {f}")
        if f not in frames:
            return 0, [], {f}
        best, chain, ext = 0, [], set()
        for g in sorted(calls.get(f, ())):
            b, c, e = deepest(g, path | {f})
            ext |= e
            if b > best:
                best, chain = b, c
        return frames[f] + best, [f, *chain], ext

    out = {}
    for entry in ENTRY_POINTS:
        b, chain, ext = deepest(entry, frozenset())
        out[entry] = {"bytes": b, "chain": chain, "external": sorted(ext)}
    return out


def first_steps(ops: np.ndarray, steps: int) -> np.ndarray:
    """The operations of ``ops`` up to and including its ``steps``-th step (resets and updates kept)."""
    ops = np.asarray(ops, dtype=float)
    i, n = 0, 0
    while i < len(ops) and n < steps:
        code = ops[i]
        if code == UPDATE:
            length = 4 + 4 * int(ops[i + 1]) + 4 * int(ops[i + 2])
        else:
            length = {STEP: 11, RESET: 4, RESET_MEASURED: 1}[code]
        n += code == STEP
        i += length
    return ops[:i]


_HEX = np.full(256, -1, dtype=np.int64)
_HEX[np.frombuffer(b"0123456789abcdef", dtype=np.uint8)] = np.arange(16)


def _hex8(text: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The 8-digit lower-case hexadecimal numbers at byte offsets ``at`` of ``text`` (uint8)."""
    digits = _HEX[text[at[:, None] + np.arange(8)]]
    if digits.size and digits.min() < 0:
        raise RuntimeError("QEMU log: an address is not 8 hexadecimal digits")
    return digits @ (16 ** np.arange(7, -1, -1, dtype=np.int64))


def _line_matches(pattern: bytes, log: bytes) -> list:
    """(offset, match) of the lines of ``log`` that start with ``pattern`` (few: the translations)."""
    first = re.match(pattern, log)
    rest = [(m.start() + 1, m) for m in re.finditer(rb"\n(?:" + pattern + rb")", log)]
    return ([(0, first)] if first else []) + rest


def executed_instructions(log: bytes) -> dict:
    """Instructions executed per translated block of a QEMU ``-d in_asm,exec,nochain`` log:
    block address -> instructions (executions x the block's size).

    The log holds each translation (``IN: symbol`` and one ``0x%08x:`` line per guest instruction,
    the first one the block's address) and each execution (``Trace N: host [flags/pc/...]``).  An
    execution is charged the size of the latest translation of its pc before it (a block QEMU
    translates again, e.g. cut short by ``cpu_io_recompile``, takes its new size from there on).
    Read with bytes and numpy operations: the log of a profile run has ~0.7 M execution lines.
    """
    text = np.frombuffer(log, dtype=np.uint8)
    size = len(log)
    newline = np.flatnonzero(text == 10)
    lines = np.concatenate([[0], newline + 1])
    lines = lines[lines + 9 <= size]
    # translations: a segment starts at each IN: line (and at the log's start), its instruction lines follow
    heads = np.array([0, *(at for at, _ in _line_matches(rb"IN:", log))], dtype=np.int64)
    insn = _line_matches(rb"0x([0-9a-f]{8}):", log)
    insn_at = np.array([at for at, _ in insn], dtype=np.int64)
    insn_pc = np.array([int(m.group(1), 16) for _, m in insn], dtype=np.int64)
    # executions: lines starting "Trace ", the pc the 8 digits after the line's first '/'
    trace = lines[(text[lines] == ord("T")) & (text[lines + 1] == ord("r")) & (text[lines + 2] == ord("a"))
                  & (text[lines + 3] == ord("c")) & (text[lines + 4] == ord("e")) & (text[lines + 5] == ord(" "))]
    slash = np.flatnonzero(text == ord("/"))
    first = np.searchsorted(slash, trace)
    if np.any(first >= len(slash)):
        raise RuntimeError("QEMU log: an execution line without its pc")
    pc_at = slash[first] + 1
    if np.any(pc_at + 8 >= size) or np.any(text[np.minimum(pc_at + 8, size - 1)] != ord("/")):
        raise RuntimeError("QEMU log: an execution line without its pc")
    pc = _hex8(text, pc_at)
    # a block's instruction lines all precede the executions after its IN: line
    seg = np.searchsorted(heads, insn_at, side="right") - 1
    if np.any(np.searchsorted(trace, insn_at) != np.searchsorted(trace, heads[seg])):
        raise RuntimeError("QEMU log: an execution line inside a translated block")
    blocks, first_insn, block_size = np.unique(seg, return_index=True, return_counts=True)
    block_pc = insn_pc[first_insn]
    # each execution: the latest translation of its pc in its segment or before
    key = block_pc * (1 << 32) + blocks
    order = np.argsort(key, kind="stable")
    key, block_pc, block_size = key[order], block_pc[order], block_size[order]
    at = np.searchsorted(key, pc * (1 << 32) + np.searchsorted(heads, trace, side="right") - 1, side="right") - 1
    block_pc, block_size = np.append(block_pc, -1), np.append(block_size, 0)  # at = -1: no translation
    charged = np.where(block_pc[at] == pc, block_size[at], 0)
    pcs, which = np.unique(pc, return_inverse=True)
    total = np.zeros(len(pcs), dtype=np.int64)
    np.add.at(total, which, charged)
    return dict(zip(pcs.tolist(), total.tolist()))


def profile(program, ops: np.ndarray, *, workdir=None, timeout: float = 1800.0) -> dict:
    """Instructions per function of replaying ``ops`` on the target, less those of the same program
    with no operation (start-up, calibration, ``erg_init_full``): where a flight's calls spend
    their instructions.  QEMU logs every translated block (``-d in_asm``) and every execution of
    one (``-d exec,nochain``); each execution is charged its block's instruction count
    (:func:`executed_instructions`), to the function (ELF symbol) holding the block's first address.

    Returns
    -------
    dict: function -> instructions, largest first
    """
    import collections

    program = Path(program)
    nm = shutil.which("arm-none-eabi-nm")
    qemu = cross_tools()["qemu-system-arm"]
    if nm is None or qemu is None:
        raise RuntimeError(missing())
    syms = []
    for line in subprocess.run([nm, "-n", str(program)], check=True, capture_output=True, text=True).stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[1] in "tTwW":
            syms.append((int(parts[0], 16), parts[2]))
    starts = np.array([a for a, _ in syms], dtype=np.int64)

    def counted(data) -> collections.Counter:
        with tempfile.TemporaryDirectory(prefix="profile-", dir=_cache(workdir)) as tmp:
            np.ascontiguousarray(data, dtype="<f8").tofile(Path(tmp) / "ops.bin")
            log = Path(tmp) / "qemu.log"
            subprocess.run([qemu, *QEMU, "-kernel", str(program), "-d", "in_asm,exec,nochain", "-D", str(log)],
                           cwd=tmp, check=True, capture_output=True, timeout=timeout, stdin=subprocess.DEVNULL)
            blocks = executed_instructions(log.read_bytes())
        out = collections.Counter()
        pcs = np.array(list(blocks), dtype=np.int64)
        for n, k in zip(blocks.values(), np.searchsorted(starts, pcs, side="right") - 1):
            out[syms[k][1] if k >= 0 else "?"] += n
        return out

    net = counted(ops)
    net.subtract(counted(np.zeros(0)))
    return {f: n for f, n in net.most_common() if n > 0}
