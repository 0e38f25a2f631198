"""The C runtime (``erg/c``) from Python, for the tests and the studies: build it with the
system compiler, step it, compare it.

- :func:`compile_c` runs the compiler once per distinct (compiler, flags, sources and the headers
  beside them): its outputs live in an on-disk cache shared by every test, xdist worker and run;
- :func:`build` compiles ``erg/c/erg.c`` with the glue in ``tests/helpers/c/``
  (``erg_c_shim.c``, ``erg_c_update_shim.c``; the stand-alone ``erg_c_driver.c``)
  into a shared library (or, with the driver, an executable) with ``cc``, through :func:`compile_c`;
- :class:`CGovernor` is a ctypes wrapper with the interface of :class:`erg.Governor`
  that the studies use (``reset``, ``step``, ``diagnostics``, ``margins``);
- :func:`run_equivalence` flies random bundles (walls and cylinders, 6- and 9-state
  models, jittered ``dt``, NaN and huge inputs, initial violations, held states,
  resets) with :class:`erg.Governor` in the loop, replays the same inputs through the
  C runtime and reports the largest ``|v_c - v_py|`` and every status mismatch.

The long runs that write ``benchmarks/results/erg_c_*.json`` are
``python -m benchmarks.c_runtime_study``.  Imported as ``helpers.erg_c`` by the tests and
as ``tests.helpers.erg_c`` by the benchmarks, so its own imports within ``tests/helpers`` are relative.
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import hashlib
import math
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import scipy.linalg

from erg import Governor
from erg.bundle import Cylinder, Wall, equilibrium_of, state_map_of
from erg.margins import Margins
from sysid.deploy.inprocess import certified_bundle, with_geofence
from sysid.deploy.export_c import input_delay, moving_constant, observer_basis

from .locks import locked
from .paper import PAPER_A, PAPER_B, PAPER_C, PAPER_D  # the seed paper's appendix model

ROOT = Path(__file__).resolve().parents[2]
RUNTIME = ROOT / "erg" / "c"
GLUE = Path(__file__).resolve().parent / "c"
SHIM = GLUE / "erg_c_shim.c"
UPDATE_SHIM = GLUE / "erg_c_update_shim.c"
DRIVER = GLUE / "erg_c_driver.c"
STRICT = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
UBSAN = ("-g", "-fsanitize=undefined", "-fno-sanitize-recover=all")
"""Flags of the undefined-behaviour-sanitizer builds (one shared library for every test that flies it)."""
STATUS_NAMES = ("ok", "held", "violation", "invalid-input", "uninitialised", "error")
C_STATUS_NAMES = STATUS_NAMES + ("delay-full",)
"""erg_status codes -> names: erg.Governor's six, then the C runtime's own ERG_DELAY_FULL (its ring full)."""


def compiler() -> str:
    """The system C compiler (``$CC``, else ``cc``, else ``gcc``)."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise RuntimeError("no C compiler found (set CC or install gcc)")
    return cc


def cache_dir(workdir=None) -> Path:
    """The directory of the compile cache (default ``$TMPDIR/erg-c-<uid>``), created if missing."""
    if workdir is None:
        workdir = Path(tempfile.gettempdir()) / f"erg-c-{os.getuid() if hasattr(os, 'getuid') else 0}"
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    return workdir


@functools.lru_cache(maxsize=None)
def compiler_identity(cc: str) -> str:
    """The compiler's resolved path, ``--version`` banner and ``-dumpmachine`` (part of every cache key:
    another compiler, or the same one upgraded, never reuses an output)."""
    path = os.path.realpath(shutil.which(cc) or cc)
    version = subprocess.run([cc, "--version"], check=True, capture_output=True, text=True, timeout=60).stdout
    machine = subprocess.run([cc, "-dumpmachine"], check=True, capture_output=True, text=True, timeout=60).stdout
    return "\n".join([path, version.strip(), machine.strip()])


OUTPUTS = {"program": ("main", ()), "shared": ("lib.so", ("-fPIC", "-shared")), "object": ("out.o", ("-c",))}
"""compile_c's output kinds -> (file name in the cache entry, compiler flags that make it)."""


def compile_c(sources, flags=(), *, output: str = "program", libs=("-lm",), cc: str | None = None,
              workdir=None) -> Path:
    """``cc FLAGS SOURCES -o OUT [LIBS]``, once per distinct input: the output is cached on disk.

    The key is a SHA-256 of :func:`compiler_identity`, the flags, the output kind, the libraries, and
    the names and bytes of every source and of every header (``*.h``) in each source's directory and
    each ``-I`` directory (directories by their order, not their path), so an edit of ``erg/c/erg.c``
    or ``erg.h`` or a regenerated ``bundle.h`` is never tested through a stale build.  Each entry is built in a fresh temporary directory and renamed
    into place whole (``os.replace``, atomic): two xdist workers that build the same entry at once
    both succeed and one rename wins; nothing half-written is ever visible.

    Parameters
    ----------
    sources : sequence of paths, ``.c`` sources (or objects of an earlier call, to link)
    flags : compiler flags (``-I`` directories included)
    output : 'program' (an executable), 'shared' (``-fPIC -shared``) or 'object' (``-c``)
    libs : libraries after the sources (not for objects)
    cc : compiler; default :func:`compiler`
    workdir : cache directory; default :func:`cache_dir`

    Returns
    -------
    Path of the output, inside its cache entry (files the compiler writes beside it, e.g. with
    ``-fstack-usage``, are in the same directory)
    """
    if output not in OUTPUTS:
        raise ValueError(f"output must be one of {sorted(OUTPUTS)}, not {output!r}")
    cc = cc or compiler()
    name, kind_flags = OUTPUTS[output]
    libs = () if output == "object" else tuple(libs)
    sources = [Path(s).resolve() for s in sources]
    args = [*flags, *kind_flags]
    dirs = list(dict.fromkeys([s.parent for s in sources]
                              + [Path(a[2:]).resolve() for a in args if a.startswith("-I") and len(a) > 2]))
    # the key names directories by their place in that list, not by their path: a copy of the same
    # files elsewhere (a test's tmp_path) is the same build
    where = {d: i for i, d in enumerate(dirs)}
    keyed = [f"-I@{where[Path(a[2:]).resolve()]}" if a.startswith("-I") and len(a) > 2 else a for a in args]
    h = hashlib.sha256(repr((compiler_identity(cc), keyed, output, libs)).encode())
    for f in sources:
        h.update(f"source @{where[f.parent]}/{f.name}".encode() + b"\0" + f.read_bytes() + b"\0")
    for i, d in enumerate(dirs):
        for f in sorted(d.glob("*.h")):
            h.update(f"header @{i}/{f.name}".encode() + b"\0" + f.read_bytes() + b"\0")
    entry = cache_dir(workdir) / f"{output}-{h.hexdigest()[:20]}"
    out = entry / name
    if not out.exists():
        with locked(entry.parent / f".{entry.name}.lock"):  # the other workers wait, then reuse it
            if not out.exists():
                _compile_into(entry, name, [cc, *args, *map(str, sources)], libs, sources)
    return out


def _compile_into(entry: Path, name: str, command, libs, sources) -> None:
    """Run ``command -o TMP/name libs`` in a fresh directory TMP and rename TMP to ``entry`` whole."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{entry.name}.", dir=entry.parent))
    try:
        proc = subprocess.run([*command, "-o", str(tmp / name), *libs], cwd=tmp, capture_output=True, text=True,
                              timeout=600)
        if proc.returncode != 0:
            raise RuntimeError(f"{command[0]} exited {proc.returncode} on {', '.join(s.name for s in sources)}: "
                               f"{proc.stderr[-2000:]}")
        os.replace(tmp, entry)
    except OSError:  # built meanwhile by another process (a non-empty directory is never replaced)
        if not (entry / name).exists():
            raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def build(real: str = "double", *, kind: str = "shared", flags=(), workdir=None, cc: str | None = None) -> Path:
    """Compile the runtime plus the glue (cached: :func:`compile_c`); returns the library
    (``kind='shared'``) or the driver.

    Parameters
    ----------
    real : 'double' or 'float', ``ERG_REAL``
    kind : 'shared' (for :class:`CGovernor`) or 'driver' (the stand-alone program)
    flags : extra compiler flags (e.g. ``-fsanitize=address,undefined``, ``-DERG_MAX_STATES=9``)
    workdir : the cache directory; default :func:`cache_dir`
    cc : compiler; default :func:`compiler`

    Returns
    -------
    Path of the built file (compiled with ``-std=c99 -Wall -Wextra -Werror -pedantic -O2``)
    """
    if kind not in ("shared", "driver"):
        raise ValueError(f"kind must be 'shared' or 'driver', not {kind!r}")
    sources = [RUNTIME / "erg.c", SHIM, UPDATE_SHIM] + ([DRIVER] if kind == "driver" else [])
    args = [*STRICT, "-O2", f"-DERG_REAL={real}", *flags, f"-I{RUNTIME}"]
    return compile_c(sources, args, output="shared" if kind == "shared" else "program", cc=cc, workdir=workdir)


def flatten(bundle, *, circulation: float = 0.0, max_bisections: int = 12) -> np.ndarray:
    """The flat array of doubles ``shim_init_flat`` reads (layout in erg_c_shim.c)."""
    U, predict = observer_basis(bundle)
    n, mw, mc = bundle.n_states, len(bundle.walls), len(bundle.cylinders)
    head = [n, mw, mc, U.shape[1], 1.0 if predict else 0.0, max_bisections, circulation,
            bundle.kappa, bundle.eta, bundle.zeta, bundle.delta]
    parts = [np.asarray(a, dtype=float).ravel() for a in (
        bundle.A, bundle.B, bundle.C, bundle.S, bundle.offset, bundle.E, bundle.e0)]
    parts += [np.array([w.c for w in bundle.walls], dtype=float).ravel(),
              np.array([w.d for w in bundle.walls], dtype=float).ravel(),
              np.array([c.center for c in bundle.cylinders], dtype=float).ravel(),
              np.array([c.radius for c in bundle.cylinders], dtype=float).ravel(),
              np.array([c.P for c in bundle.certificates], dtype=float).ravel(), U.ravel(),
              *(np.zeros(3) if getattr(bundle, k, None) is None else np.asarray(getattr(bundle, k), dtype=float)
                for k in ("u0", "y0"))]
    delay = input_delay(bundle)
    parts += [np.array([float(bundle.dt), 0.0 if delay is None else 1.0]),
              np.zeros(3) if delay is None else delay]
    return np.ascontiguousarray(np.concatenate([np.array(head, dtype=float), *parts]))


FAMILY_KINDS = {("wall", "horizontal"): 0, ("wall", "any"): 1, ("cylinder", None): 2}
"""erg.h's ERG_FAMILY_* codes."""
UPDATE_STATUSES = ("ok", "pending", "refused", "")
"""erg_update_status codes -> the status word of erg.Governor.update_geofence."""


def flatten_geometry(bundle) -> np.ndarray:
    """The flat geometry (families and cells) ``shim_init_geometry`` reads (layout in erg_c_update_shim.c)."""
    fams = list(getattr(bundle, "families", ()))
    cells = list(getattr(bundle, "cells", ()))
    ovs = list(getattr(bundle, "overlaps", ()))
    parts = [[len(fams), len(cells), len(ovs)], [FAMILY_KINDS[(f.kind, f.normals)] for f in fams]]
    parts += [np.asarray(f.P, dtype=float).ravel() for f in fams]
    parts += [[len(c.walls) for c in cells]]
    parts += [np.asarray(w.c, dtype=float) for c in cells for w in c.walls]
    parts += [[float(w.d) for c in cells for w in c.walls]]
    parts += [[float(k) for o in ovs for k in o.cells]]
    parts += [np.asarray(o.portal, dtype=float) for o in ovs]
    parts += [[float(o.clearance) for o in ovs]]
    parts += [list(moving_constant(bundle))]
    return np.ascontiguousarray(np.concatenate([np.asarray(a, dtype=float).ravel() for a in parts]))


def flatten_update(walls, cylinders, reaction_time) -> np.ndarray:
    """The flat update ``shim_update`` reads: walls ``(c, d[, name])``, cylinders
    ``(center, radius[, name[, max_speed]])`` as :meth:`erg.Governor.update_geofence` takes them."""
    walls, cylinders = list(walls), list(cylinders)
    wc = [np.asarray(w[0], dtype=float).reshape(3) for w in walls]
    wd = [float(w[1]) for w in walls]
    cc = [np.asarray(c[0], dtype=float).reshape(2) for c in cylinders]
    cr = [float(c[1]) for c in cylinders]
    cs = [float(c[3]) if len(c) == 4 else 0.0 for c in cylinders]
    parts = [[len(walls), len(cylinders), float(reaction_time)], *wc, wd, *cc, cr, cs]
    return np.ascontiguousarray(np.concatenate([np.asarray(a, dtype=float).ravel() for a in parts]))


_DP = ctypes.POINTER(ctypes.c_double)


def load(path) -> ctypes.CDLL:
    """The shared library built by :func:`build`, with its argument types set."""
    lib = ctypes.CDLL(str(path))
    lib.shim_sizeof.restype = ctypes.c_int
    lib.shim_init_flat.argtypes = [ctypes.c_void_p, _DP]
    lib.shim_init_flat.restype = ctypes.c_int
    lib.shim_run.argtypes = [ctypes.c_void_p, ctypes.c_int, _DP, _DP]
    lib.shim_run.restype = None
    lib.erg_step.argtypes = [ctypes.c_void_p, _DP, _DP, ctypes.c_double, _DP]
    lib.erg_step.restype = ctypes.c_int
    lib.erg_reset.argtypes = [ctypes.c_void_p, _DP]
    lib.erg_reset.restype = None
    lib.shim_diag.argtypes = [ctypes.c_void_p, _DP]
    lib.shim_diag.restype = None
    lib.shim_init_geometry.argtypes = [ctypes.c_void_p, _DP, _DP]
    lib.shim_init_geometry.restype = ctypes.c_int
    lib.shim_update.argtypes = [ctypes.c_void_p, _DP]
    lib.shim_update.restype = ctypes.c_int
    lib.shim_dyn_state.argtypes = [ctypes.c_void_p, _DP]
    lib.shim_dyn_state.restype = None
    lib.shim_moving_state.argtypes = [ctypes.c_void_p, _DP]
    lib.shim_moving_state.restype = None
    lib.shim_delay_state.argtypes = [ctypes.c_void_p, _DP]
    lib.shim_delay_state.restype = None
    return lib


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(_DP)


@dataclasses.dataclass(frozen=True)
class CDiagnostics:
    """What the last C step did: ``status``, ``delta``, ``step_fraction``, and per constraint
    ``gamma``, ``V`` and (float build) ``eps``, the rounding bound the accepted margin beat."""

    status: str
    delta: float
    step_fraction: float
    gamma: np.ndarray
    V: np.ndarray
    eps: np.ndarray


class CGovernor:
    """:class:`erg.Governor`'s interface on the C runtime (through ctypes).

    Parameters
    ----------
    bundle : erg.bundle.Bundle
    lib : ctypes.CDLL from :func:`load`
    circulation, max_bisections : as for :class:`erg.Governor`
    """

    def __init__(self, bundle, lib, *, circulation: float = 0.0, max_bisections: int = 12):
        self.lib = lib
        self.bundle = bundle
        self._mem = ctypes.create_string_buffer(lib.shim_sizeof())
        self._flat = flatten(bundle, circulation=circulation, max_bisections=max_bisections)
        if getattr(bundle, "families", ()) or getattr(bundle, "cells", ()):
            self._geo = flatten_geometry(bundle)
            rc = lib.shim_init_geometry(self._mem, _ptr(self._flat), _ptr(self._geo))
        else:
            rc = lib.shim_init_flat(self._mem, _ptr(self._flat))
        if rc != 0:
            raise ValueError(f"erg_init refused the bundle (code {rc})")
        self.margins = Margins.from_bundle(bundle)
        m = len(bundle.certificates)
        self._m = m
        self._x = (ctypes.c_double * 6)()
        self._p = (ctypes.c_double * 3)()
        self._v = (ctypes.c_double * 3)()
        self._v0 = (ctypes.c_double * 3)()
        self._diag = np.zeros(3 + 3 * 1024)  # room for any ERG_MAX_CONSTRAINTS (updates change m)
        # the state buffers the per-step properties fill, and their pointers, made once
        self._dyn, self._mov = np.zeros(8), np.zeros(6)
        self._dyn_p, self._mov_p, self._diag_p = _ptr(self._dyn), _ptr(self._mov), _ptr(self._diag)
        self.status = "uninitialised"

    def reset(self, v0=None) -> None:
        """``erg_reset``: ``v0`` (3,) [m] or None (start from the next measured position)."""
        if v0 is None:
            self.lib.erg_reset(self._mem, None)
        else:
            self._v0[:] = [float(a) for a in np.asarray(v0, dtype=float).reshape(3)]
            self.lib.erg_reset(self._mem, self._v0)

    def step(self, x, p_des, dt) -> np.ndarray:
        """``erg_step``: returns v (3,) [m]; the status is in :attr:`status`."""
        self._x[:] = [float(a) for a in x]
        self._p[:] = [float(a) for a in p_des]
        s = self.lib.erg_step(self._mem, self._x, self._p, float(dt), self._v)
        self.status = C_STATUS_NAMES[s]
        return np.array(self._v[:])

    def update_geofence(self, walls=(), cylinders=(), *, reaction_time: float = 0.0) -> str:
        """``erg_update_geofence``: ``"ok"``, ``"pending"`` or ``"refused"`` (the word of the Python status)."""
        u = flatten_update(walls, cylinders, reaction_time)
        return UPDATE_STATUSES[self.lib.shim_update(self._mem, _ptr(u))]

    @property
    def dynamic_state(self) -> dict:
        """update (word), update_reason (ERG_R_*), update_index, cell, target_cell (-1: none),
        pending (bool: an update waits), switches, m (constraints in force)."""
        out = self._dyn
        self.lib.shim_dyn_state(self._mem, self._dyn_p)
        return {"update": UPDATE_STATUSES[int(out[0])], "update_reason": int(out[1]), "update_index": int(out[2]),
                "cell": int(out[3]), "target_cell": int(out[4]), "pending": bool(out[5]),
                "switches": int(out[6]), "m": int(out[7])}

    @property
    def moving_state(self) -> dict:
        """The pacing rule: evading (index among the last update's cylinders, -1: none),
        evade_blocked, dt_over (bools), n_moving, pace [m/s], tube [m]."""
        out = self._mov
        self.lib.shim_moving_state(self._mem, self._mov_p)
        return {"evading": int(out[0]), "evade_blocked": bool(out[1]), "dt_over": bool(out[2]),
                "n_moving": int(out[3]), "pace": float(out[4]), "tube": float(out[5])}

    @property
    def delay_state(self) -> dict:
        """The input-delay ring (entries, span [s]), the last reference sent (3,), the applied
        reference ``v`` (3,) and the last step's model state ``x_model`` (n,) (predicted over the delay)."""
        n = self.bundle.n_states
        out = np.zeros(8 + n)
        self.lib.shim_delay_state(self._mem, _ptr(out))
        return {"entries": int(out[0]), "span": float(out[1]), "sent": out[2:5].copy(), "v": out[5:8].copy(),
                "x_model": out[8:].copy()}

    def run(self, records: np.ndarray) -> np.ndarray:
        """A batch of step records (k, 14) -> outputs (k, 6) (layouts in erg_c_shim.c)."""
        rec = np.ascontiguousarray(records, dtype=float)
        out = np.zeros((rec.shape[0], 6))
        self.lib.shim_run(self._mem, rec.shape[0], _ptr(rec), _ptr(out))
        return out

    @property
    def diagnostics(self) -> CDiagnostics:
        self.lib.shim_diag(self._mem, self._diag_p)
        d, m = self._diag, self.dynamic_state["m"]
        return CDiagnostics(C_STATUS_NAMES[int(d[0])], float(d[1]), float(d[2]), d[3:3 + m].copy(),
                            d[3 + m:3 + 2 * m].copy(), d[3 + 2 * m:3 + 3 * m].copy())


def run_driver(driver, bundle, records, *, circulation=0.0, max_bisections=12, env=None) -> np.ndarray:
    """Run the stand-alone driver on step records (k, 14); returns the outputs (k, 6)."""
    flat = flatten(bundle, circulation=circulation, max_bisections=max_bisections)
    rec = np.ascontiguousarray(records, dtype=float)
    data = np.concatenate([[float(flat.size)], flat, [float(rec.shape[0])], rec.ravel()]).astype(float)
    proc = subprocess.run([str(driver)], input=data.tobytes(), capture_output=True, timeout=600, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"driver exited {proc.returncode}: {proc.stderr.decode(errors='replace')[-2000:]}")
    return np.frombuffer(proc.stdout, dtype=float).reshape(rec.shape[0], 6)


# ---------------------------------------------------------------- random bundles and flights


def lag_model(K=0.3, tau=0.1):
    """9-state ``[p; p_dot; a + K p]`` model (a: lagged acceleration), ``S = [I6; 0]``."""
    m, kp, kd = 0.47, np.diag([0.5, 0.5, 0.8]), np.diag([0.5, 0.5, 0.4])
    I3, Z3 = np.eye(3), np.zeros((3, 3))
    A = np.block([[Z3, I3, Z3], [Z3, Z3, I3], [-kp / (m * tau), -kd / (m * tau), -I3 / tau]])
    B = np.vstack([Z3, Z3, kp / (m * tau)])
    T = np.block([[I3, Z3, Z3], [Z3, I3, Z3], [K * I3, Z3, I3]])
    Ti = np.linalg.inv(T)
    return T @ A @ Ti, T @ B, np.hstack([I3, Z3, Z3]), np.vstack([np.eye(6), np.zeros((3, 6))])


def random_six_state(rng):
    """A random Hurwitz model on ``[p; ~p_dot]`` with ``C = [I3 0]`` (second-order axes, weak coupling)."""
    while True:
        kp, kd = rng.uniform(0.5, 3.0, 3), rng.uniform(0.6, 3.0, 3)
        A = np.block([[rng.uniform(-0.08, 0.0, 3) * np.eye(3), np.diag(rng.uniform(0.95, 1.0, 3))],
                      [-np.diag(kp), -np.diag(kd)]])
        A = A + 0.03 * rng.standard_normal((6, 6)) * (rng.random() < 0.5)
        B = np.vstack([np.diag(rng.uniform(0.0, 0.07, 3)), np.diag(kp * rng.uniform(0.85, 1.0, 3))])
        if np.linalg.eigvals(A).real.max() < -0.05:
            return A, B, PAPER_C.copy(), PAPER_D.copy()


def random_geofence(rng, p0, n_walls, n_cyl, clearance=0.15):
    """Walls (random normals, any length) and vertical cylinders, all at least ``clearance`` from ``p0``."""
    walls = []
    for i in range(n_walls):
        n = rng.normal(size=3)
        n[2] *= rng.uniform(0.2, 1.0)
        n /= np.linalg.norm(n)
        scale = float(rng.uniform(0.5, 3.0))
        walls.append(Wall(f"w{i}", scale * n, scale * float(rng.uniform(clearance, 1.5) - n @ p0)))
    cyls = []
    while len(cyls) < n_cyl:
        c = p0[:2] + rng.uniform(-2.0, 2.0, 2)
        r = float(rng.uniform(0.03, 0.3))
        if np.hypot(*(c - p0[:2])) > r + clearance:
            cyls.append(Cylinder(f"c{len(cyls)}", c, r))
    return walls, cyls


def random_bundle(rng, states: int):
    """A certified bundle on a random geofence: 6 states (the appendix model or a random one) or
    9 states (a lag model in a random basis, sometimes with an output offset ``y0``), whose state
    map, offset and equilibrium map are the model's (``erg.bundle.state_map_of``, ``equilibrium_of``)."""
    p0 = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-1.5, -0.8)])
    n_walls = int(rng.integers(0, 7))
    n_cyl = int(rng.integers(0 if n_walls else 1, 9))
    walls, cyls = random_geofence(rng, p0, n_walls, n_cyl)
    zeta = float(rng.uniform(0.3, 0.8))
    erg = {"kappa": float(rng.uniform(1.0, 40.0)), "eta": float(rng.uniform(0.02, 0.2)),
           "zeta": zeta, "delta": float(rng.uniform(0.05, zeta - 0.05))}
    if states == 6:
        model = (PAPER_A, PAPER_B, PAPER_C, PAPER_D) if rng.random() < 0.4 else random_six_state(rng)
        return certified_bundle(*model, walls=walls, cylinders=cyls, erg=erg), p0
    A, B, C, S = lag_model(K=float(rng.uniform(0.0, 0.5)), tau=float(rng.uniform(0.05, 0.2)))
    Q, _ = np.linalg.qr(rng.standard_normal((9, 9)))  # a random, well-conditioned basis
    T = Q @ np.diag(rng.uniform(0.5, 2.0, 9))
    Ti = np.linalg.inv(T)
    A, B, C = T @ A @ Ti, T @ B, C @ Ti
    base = certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=[], cylinders=[], erg=erg)
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((3, 12))]]) / 120.0)
    y0 = rng.uniform(-0.05, 0.05, 3) if rng.random() < 0.5 else np.zeros(3)
    S, offset = state_map_of(A, C, y0)  # pinv([C; C A]): T S of the lag model's S is not (T is not orthogonal)
    E, e0 = equilibrium_of(A, B, C, None, y0)
    b = dataclasses.replace(base, A=A, B=B, C=C, Ad=M[:9, :9], Bd=M[:9, 9:], S=S, offset=offset,
                            E=E, e0=e0, y0=y0)
    return with_geofence(b, walls, cyls), p0


def fly(bundle, rng, steps: int, *, p0, circulation: float = 0.0, noise: float | None = None,
        max_dt: float = 0.05, resync: bool = False):
    """A closed-loop flight of the linear plant with :class:`erg.Governor`; returns the step
    records (steps, 14) and the Python outputs (steps, 6) (layouts in erg_c_shim.c).

    Events, all random: new requests (admissible or not, sometimes NaN or huge), a new
    nominal ``dt`` now and then, jittered every step (sometimes 0, negative or NaN),
    noise bursts that leave the certified set (held), gross measurement errors, resets
    to a given ``v0`` (possibly inadmissible) or to the measured state after a jump out
    of the geofence (initial violation), invalid input before the first step
    (uninitialised).

    ``resync``: every step after an ``ok`` one starts the C runtime from the Python ``v``
    (record op 3), so each step is compared from the same reference (as
    ``tests/erg/test_governor_reference.py`` does): long steps (``kappa dt`` large) make the
    governor's Euler map unstable near the field's rest point, and a free-running
    comparison then measures the amplification of rounding, not the implementation."""
    n = bundle.n_states
    A, B, C = bundle.A, bundle.B, bundle.C
    offset = np.asarray(bundle.offset, dtype=float)
    gov = Governor(bundle, circulation=circulation)
    G = C @ bundle.E
    g0 = C @ bundle.e0 + offset[:3]
    noise = float(rng.choice([0.0, 1e-3, 3e-3])) if noise is None else noise
    rec = np.zeros((steps, 14))
    out = np.zeros((steps, 8))
    x_true = bundle.E @ np.linalg.solve(G, p0 - g0) + bundle.e0
    v_plant = np.linalg.solve(G, p0 - g0)
    # the plant: x = x_dev + C^+ y0 (the model's absolute state), x_dev' = A x_dev + B (v - u0)
    u0, y0 = (np.zeros(3) if getattr(bundle, k, None) is None else np.asarray(getattr(bundle, k), dtype=float)
              for k in ("u0", "y0"))
    xs = np.linalg.pinv(C) @ y0
    p_des = p0.copy()
    dt_nom = 1.0 / 120.0
    lam, W = np.linalg.eig(A)
    Wi = np.linalg.inv(W)
    WiB = Wi @ B
    mg = gov.margins
    back_at = -1
    for k in range(steps):
        op, v0 = 0, np.zeros(3)
        if k == back_at:  # back inside at the start, from rest
            v0 = np.linalg.solve(G, p0 - g0)
            x_true = bundle.E @ v0 + bundle.e0
            op, v_plant = 1, v0
        elif k == 0 or rng.random() < 0.004:
            r = rng.random()
            if r < 0.4:
                op, v0 = 1, np.linalg.solve(G, C @ x_true + offset[:3] - g0) + rng.normal(0, 0.02, 3)
            elif r < 0.7:
                op = 2
            else:  # jump outside the geofence, then start from the measurement: initial violation
                op = 2
                back_at = k + int(rng.integers(10, 60))
                if mg.n_constraints:
                    i = int(rng.integers(mg.n_constraints))
                    p = C @ x_true + offset[:3]
                    if i < mg.n_walls:
                        p = p - (mg.distance(p)[i] + rng.uniform(0.01, 0.3)) * mg.c_hat[i]
                    else:
                        j = i - mg.n_walls
                        p = np.r_[mg.centers[j] + rng.uniform(-0.5, 0.5, 2) * mg.radii[j], p[2]]
                    x_true = bundle.E @ np.linalg.solve(G, p - g0) + bundle.e0 + rng.normal(0, 0.01, n)
        if rng.random() < 0.006 or k == 0:
            p_des = rng.uniform([-3.0, -3.0, -2.5], [3.0, 3.0, 0.0])
            if rng.random() < 0.3 and mg.n_cylinders:  # straight behind a cylinder
                j = int(rng.integers(mg.n_cylinders))
                p_des = np.r_[2 * mg.centers[j] - (C @ x_true)[:2], p_des[2]]
        if rng.random() < 0.01:
            dt_nom = float(rng.choice([1.0 / 120.0, 1.0 / 500.0, 1.0 / 60.0, rng.uniform(0.002, max_dt)]))
        dt = dt_nom * (1.0 + 0.05 * rng.uniform(-1.0, 1.0)) if rng.random() < 0.7 else dt_nom
        if rng.random() < 0.003:
            dt = float(rng.uniform(0.1, 10 * max_dt))  # a gap: frames lost
        meas = np.concatenate([C @ x_true, C @ (A @ x_true + B @ v_plant)]) + offset
        meas = meas + noise * rng.standard_normal(6)
        if k % 400 >= 385:
            meas = meas + 0.3 * rng.standard_normal(6)  # burst: outside the certified set
        p_step = p_des.copy()
        r = rng.random()
        if r < 0.004:
            meas[int(rng.integers(6))] = rng.choice([np.nan, np.inf, -np.inf, 1e7, -3e6, 1e300])
        elif r < 0.008:
            p_step[int(rng.integers(3))] = rng.choice([np.nan, np.inf, 2e6, -1e9])
        elif r < 0.010:
            dt = float(rng.choice([0.0, -dt_nom, np.nan, np.inf]))
        elif r < 0.011:
            meas[int(rng.integers(6))] = rng.choice([999999.0, -999999.0])  # large but valid
        if op == 1:
            gov.reset(v0)
        elif op == 2:
            gov.reset(None)
            if rng.random() < 0.3:
                dt = np.nan  # invalid input before the first step: uninitialised
        with np.errstate(all="ignore"):  # overflowing margins are part of the test
            v = gov.step(meas, p_step, dt)
        d = gov.diagnostics
        if resync and op == 0 and k and out[k - 1, 0] == 0:
            op, v0 = 3, out[k - 1, 1:4]
        rec[k] = np.concatenate([[op], v0, meas, p_step, [dt]])
        out[k] = np.concatenate([[STATUS_NAMES.index(d.status)], v, [d.delta, d.step_fraction],
                                 _tie_columns(d)])
        if np.all(np.isfinite(v)) and np.all(np.abs(v) < 1e3):
            v_plant = v
        h = dt if (math.isfinite(dt) and 0.0 < dt < 10.0) else dt_nom
        ed = np.exp(lam * h)  # exact discretisation in the modal basis of A (Hurwitz)
        x_true = xs + (W @ (ed * (Wi @ (x_true - xs)) + (ed - 1.0) / lam * (WiB @ (v_plant - u0)))).real
    return rec, out


TIE = 1e-12
"""A step whose smallest margin is within ``TIE`` x (1 + |Gamma| + |V|) of zero is a tie: its
sign, hence ok vs held and the accepted step fraction (a step of ~0 length either way), is
decided by the last bits of the sums, whose order differs between numpy's BLAS and C."""


def _tie_columns(d) -> list:
    """Python's smallest margin and the magnitude it is the difference of (for :func:`compare`)."""
    finite = np.isfinite(d.margin)
    if not finite.any():
        return [math.inf, 0.0]
    i = int(np.argmin(np.where(finite, d.margin, np.inf)))
    return [float(d.margin[i]), float(abs(d.gamma[i]) + abs(d.V[i]))]


def compare(py: np.ndarray, c: np.ndarray) -> dict:
    """Largest |v_c - v_py| [m] (NaN = NaN), status and step-fraction mismatches (outside ties:
    see :data:`TIE`), ties, and the largest relative difference of Delta.

    ``py`` (k, 8): the Python outputs with its smallest margin and its magnitude; ``c`` (k, 6)."""
    v_py, v_c = py[:, 1:4], c[:, 1:4]
    tie = np.abs(py[:, 6]) <= TIE * (1.0 + py[:, 7])
    status_bad = py[:, 0] != c[:, 0]
    fraction_bad = py[:, 5] != c[:, 5]
    both_nan = np.isnan(v_py) & np.isnan(v_c)
    dv = np.where(both_nan, 0.0, np.abs(v_c - v_py))
    dv = np.where(np.isnan(dv), np.inf, dv)
    scale = 1.0 + np.abs(py[:, 4])
    with np.errstate(invalid="ignore"):  # inf - inf where Delta overflowed in both
        dd = np.abs(c[:, 4] - py[:, 4]) / scale
    dd = np.where((py[:, 4] == c[:, 4]), 0.0, dd)
    dd = np.where(tie, 0.0, dd)
    return {
        "max_abs_dv": float(dv.max(initial=0.0)),
        "status_mismatches": int((status_bad & ~tie).sum()),
        "fraction_mismatches": int((fraction_bad & ~tie).sum()),
        "tie_steps": int(tie.sum()),
        "ties_decided_differently": int(((status_bad | fraction_bad) & tie).sum()),
        "max_rel_delta_error": float(np.nan_to_num(dd, nan=np.inf).max(initial=0.0)),
        "statuses": {name: int((py[:, 0] == i).sum()) for i, name in enumerate(STATUS_NAMES)},
    }


def long_step_flight(bundle, rng, steps: int, *, p0, long_dt: float = 2.0, every: int = 10,
                     noise: float = 1e-3, requests: int = 6):
    """A closed-loop flight of the linear plant with :class:`erg.Governor` in which every
    ``every``-th step is ``long_dt`` [s] long (frames lost, a stalled loop) and the others 1/120 s;
    the requests jump between random points (admissible or not) every ``steps // requests`` steps.
    Returns (records (steps, 14), Python outputs (steps, 8)), free-running (no resynchronisation):
    the C runtime must follow the same, bounded path (``erg.governor.SUBSTEP_DT``)."""
    A, B, C = bundle.A, bundle.B, bundle.C
    offset = np.asarray(bundle.offset, dtype=float)
    gov = Governor(bundle)
    G = C @ bundle.E
    g0 = C @ bundle.e0 + offset[:3]
    v_plant = np.linalg.solve(G, p0 - g0)
    x_true = bundle.E @ v_plant + bundle.e0
    lam, W = np.linalg.eig(A)
    Wi = np.linalg.inv(W)
    WiB = Wi @ B
    rec, out = np.zeros((steps, 14)), np.zeros((steps, 8))
    p_des = p0.copy()
    for k in range(steps):
        if k % max(1, steps // requests) == 0:
            p_des = rng.uniform([-2.5, -2.5, -2.0], [2.5, 2.5, -0.3])
        dt = long_dt if k % every == every - 1 else 1.0 / 120.0
        meas = np.concatenate([C @ x_true, C @ (A @ x_true + B @ v_plant)]) + offset
        meas = meas + noise * rng.standard_normal(6)
        v = gov.step(meas, p_des, dt)
        d = gov.diagnostics
        rec[k] = np.concatenate([[0.0], np.zeros(3), meas, p_des, [dt]])
        out[k] = np.concatenate([[STATUS_NAMES.index(d.status)], v, [d.delta, d.step_fraction],
                                 _tie_columns(d)])
        if np.all(np.isfinite(v)):
            v_plant = v
        ed = np.exp(lam * dt)
        x_true = (W @ (ed * (Wi @ x_true) + (ed - 1.0) / lam * (WiB @ v_plant))).real
    return rec, out


def inadmissible_ok(bundle, out: np.ndarray) -> int:
    """Steps of ``out`` (k, >= 4: status, v) with status ok whose reference is not strictly admissible:
    its equilibrium position ``p_bar(v)`` on or outside a constraint (recomputed from the bundle)."""
    mg = Margins.from_bundle(bundle)
    ok = out[:, 0] == 0
    if not mg.n_constraints or not ok.any():
        return 0
    p_bar = out[ok, 1:4] @ mg.G.T + mg.g0
    return int((mg.distance_many(p_bar).min(axis=1) <= 0.0).sum())


def run_long_step_equivalence(n_flights: int, seed: int, lib, *, steps: int = 600, long_dt: float = 2.0,
                              every: int = 10, states: int = 6) -> dict:
    """:func:`long_step_flight` on random bundles, each replayed in C (free-running); the worst of
    :func:`compare` over the flights, and the inadmissible ok references (true equilibrium outside)."""
    rng = np.random.default_rng(seed)
    worst = {"max_abs_dv": 0.0, "status_mismatches": 0, "fraction_mismatches": 0, "steps": 0,
             "inadmissible_ok": 0}
    for _ in range(n_flights):
        b, p0 = random_bundle(rng, states)
        rec, py = long_step_flight(b, rng, steps, p0=p0, long_dt=long_dt, every=every)
        c = CGovernor(b, lib).run(rec)
        res = compare(py, c)
        worst["max_abs_dv"] = max(worst["max_abs_dv"], res["max_abs_dv"])
        worst["status_mismatches"] += res["status_mismatches"]
        worst["fraction_mismatches"] += res["fraction_mismatches"]
        worst["steps"] += steps
        worst["inadmissible_ok"] += inadmissible_ok(b, py) + inadmissible_ok(b, c)
    return worst


def error_flight(steps: int = 40):
    """A bundle and inputs whose margins overflow (P scaled by 1e300, the state far from the
    equilibrium and the equilibrium far from the wall): Gamma = V = inf, a NaN margin, status
    ``error``; then a reset and ordinary steps.  Returns (bundle, records)."""
    wall = Wall("far", np.array([1.0, 0.0, 0.0]), 5e4)
    b = certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=[wall])
    b = with_geofence(b, [wall], [], P=[1e300 * b.certificates[0].P])
    rec = np.zeros((steps, 14))
    for k in range(steps):
        far = k < steps // 2
        x = np.array([0.0, 0.0, -1.0, 9e5 if far else 0.0, 0.0, 0.0])
        op = 2 if k == steps // 2 else 0
        rec[k] = np.concatenate([[op], np.zeros(3), x, [1.0, 0.0, -1.0], [1.0 / 120.0]])
    return b, rec


def replay(bundle, rec, *, circulation=0.0):
    """Python outputs (k, 6) of step records (k, 14)."""
    gov = Governor(bundle, circulation=circulation)
    out = np.zeros((rec.shape[0], 8))
    for k, r in enumerate(rec):
        if r[0] == 1:
            gov.reset(r[1:4])
        elif r[0] == 2:
            gov.reset(None)
        with np.errstate(all="ignore"):
            v = gov.step(r[4:10], r[10:13], r[13])
        d = gov.diagnostics
        out[k] = np.concatenate([[STATUS_NAMES.index(d.status)], v, [d.delta, d.step_fraction],
                                 _tie_columns(d)])
    return out


def run_equivalence(total_steps: int, seed: int, lib, *, steps_per_flight: int = 1000) -> dict:
    """Random flights until ``total_steps``: half 6-state, half 9-state bundles; each replayed in C.

    Returns
    -------
    dict: ``steps``, ``flights``, the worst of :func:`compare` over all flights, status
    counts, and the flights' kinds (states, walls, cylinders, circulation)
    """
    rng = np.random.default_rng(seed)
    worst = {"max_abs_dv": 0.0, "status_mismatches": 0, "fraction_mismatches": 0, "tie_steps": 0,
             "ties_decided_differently": 0, "max_rel_delta_error": 0.0}
    statuses = dict.fromkeys(STATUS_NAMES, 0)
    flights = []
    done = 0
    while done < total_steps:
        states = 6 if len(flights) % 2 == 0 else 9
        resync = len(flights) % 4 >= 2  # half free-running at flight rates, half from the same v
        bundle, p0 = random_bundle(rng, states)
        if not resync:
            bundle = dataclasses.replace(bundle, kappa=float(rng.uniform(1.0, 8.0)))
        circ = 0.0 if rng.random() < 0.5 else float(rng.uniform(0.3, 2.0))
        steps = min(steps_per_flight, total_steps - done)
        rec, py = fly(bundle, rng, steps, p0=p0, circulation=circ, resync=resync,
                      max_dt=0.5 if resync else 1.0 / 60.0)
        c = CGovernor(bundle, lib, circulation=circ).run(rec)
        res = compare(py, c)
        worst["inadmissible_ok"] = worst.get("inadmissible_ok", 0) + inadmissible_ok(bundle, py) + inadmissible_ok(bundle, c)
        worst["ok_steps"] = worst.get("ok_steps", 0) + int((py[:, 0] == 0).sum())
        for key in ("max_abs_dv", "max_rel_delta_error"):
            worst[key] = max(worst[key], res[key])
        for key in ("status_mismatches", "fraction_mismatches", "tie_steps", "ties_decided_differently"):
            worst[key] += res[key]
        for name in STATUS_NAMES:
            statuses[name] += res["statuses"][name]
        flights.append({"states": states, "walls": len(bundle.walls), "cylinders": len(bundle.cylinders),
                        "circulation": circ, "kappa": bundle.kappa, "resync": resync, "steps": steps, "max_abs_dv": res["max_abs_dv"],
                        "status_mismatches": res["status_mismatches"]})
        done += steps
    b, rec = error_flight()
    res = compare(replay(b, rec), CGovernor(b, lib).run(rec))
    for name in STATUS_NAMES:
        statuses[name] += res["statuses"][name]
    worst["max_abs_dv"] = max(worst["max_abs_dv"], res["max_abs_dv"])
    worst["status_mismatches"] += res["status_mismatches"]
    return {"steps": done + rec.shape[0], "flights": len(flights) + 1, **worst, "statuses": statuses,
            "flight_kinds": flights}


def float_study(total_steps: int, seed: int, lib_float, *, steps_per_flight: int = 1000) -> dict:
    """The single-precision build against :class:`erg.Governor` on random 6-state bundles
    (identity state map, so the model state is the measurement itself).

    Each step starts the float runtime from the Python ``v`` (record op 3) and compares:
    ``dv`` = |v_float - v_python| [m] and the statuses; and, on every accepted float step,
    the margins recomputed in double at the returned ``v`` (``margin_double``, which must be
    >= 0: rounding never certifies a crossing) and how much of the rounding bound ``eps``
    the float error used (``|m_float - m_double| / (eps / 2)``, < 1 if the bound holds).
    """
    rng = np.random.default_rng(seed)
    dvs, agree, n_steps, accepted = [], 0, 0, 0
    worst_margin, worst_ratio, tightened = math.inf, 0.0, 0
    while n_steps < total_steps:
        bundle, p0 = random_bundle(rng, 6)
        steps = min(steps_per_flight, total_steps - n_steps)
        rec, py = fly(bundle, rng, steps, p0=p0, resync=True, max_dt=0.1)
        gov = CGovernor(bundle, lib_float)
        mg = Margins.from_bundle(bundle)
        for k, r in enumerate(rec):
            if r[0] == 1:
                gov.reset(r[1:4])
            elif r[0] == 2:
                gov.reset(None)
            elif r[0] == 3:
                gov.reset(r[1:4])  # continue from the Python v (no observer state to keep: 6 states)
            v = gov.step(r[4:10], r[10:13], r[13])
            d = gov.diagnostics
            n_steps += 1
            agree += d.status == STATUS_NAMES[int(py[k, 0])]
            if np.all(np.isfinite(v)) and np.all(np.isfinite(py[k, 1:4])):
                dvs.append(float(np.abs(v - py[k, 1:4]).max()))
            if d.status == "ok" and d.step_fraction > 0 and mg.n_constraints:
                accepted += 1
                tightened += d.step_fraction < py[k, 5]
                with np.errstate(all="ignore"):
                    gam = mg.gamma(v)
                    m_double = gam - mg.lyapunov(r[4:10], v)
                scale = 1.0 + np.abs(gam) + np.abs(d.V)
                worst_margin = min(worst_margin, float((m_double / scale).min()))
                err = np.abs((d.gamma - d.V) - m_double)
                worst_ratio = max(worst_ratio, float((err / (0.5 * d.eps)).max()))
    dv = np.array(dvs)
    return {"steps": n_steps, "status_agreement": agree / n_steps, "accepted_float_steps": accepted,
            "steps_shortened_by_the_bound": int(tightened),
            "dv_median_m": float(np.median(dv)), "dv_p99_m": float(np.quantile(dv, 0.99)),
            "dv_max_m": float(dv.max()),
            "min_double_margin_relative": worst_margin, "max_error_over_half_bound": worst_ratio}


# ---------------------------------------------------------------- updates and cells, side by side


def fly_dynamic(bundle, lib, *, p0, requests, steps: int, events=(), noise: float = 0.0, seed: int = 0,
                circulation: float = 0.0, dt: float = 1.0 / 120.0, lib_float=None) -> dict:
    """Fly :class:`erg.Governor` and the C runtime side by side on the same inputs, with updates.

    The linear plant follows the Python reference (exact discretisation at 120 Hz; measured
    ``[p; p_dot]`` with optional noise); the C runtime gets the same measurement, request and
    ``dt`` every step, and the same updates at the same steps (no resynchronisation: the C
    governor runs free).

    Parameters
    ----------
    bundle : erg.bundle.Bundle (with families and/or cells)
    lib : ctypes.CDLL from :func:`load`
    p0 : (3,) start position [m]
    requests : {step: p_des (3,)}, the request from that step on
    events : {step: (walls, cylinders, reaction_time)} or {step: callable(p) -> (walls, cylinders, tau)},
        an update given to both before that step (``p``: the true position then)
    noise : float, std of the measurement noise [m, m/s]
    dt : float, the step [s] (the plant is discretised exactly over it)
    lib_float : optional second library (e.g. the float build) flown free on the same inputs;
        its largest ``|v - v_py|`` is ``float_max_abs_dv``

    Returns
    -------
    dict: ``max_abs_dv`` [m], ``status_mismatches`` (step statuses), ``update_mismatches`` (the
    word returned by each update, and after every step), ``cell_mismatches``, ``updates`` (the
    Python statuses returned), ``statuses`` (Python step-status counts), ``cells`` (Python cell
    per step), ``positions`` (steps, 3), ``in_force_min_distance`` (smallest signed distance of
    the true position to a constraint in force, per step), ``evading_mismatches`` (the moving
    cylinder each step evaded, ``blocked`` and ``dt > MOVING_DT_MAX`` flags of the pacing rule),
    ``evading`` (Python's per step), ``obstacles`` (per step: the last update's moving cylinders
    as ``(center, radius)``)
    """
    rng = np.random.default_rng(seed)
    dt = float(dt)
    n = bundle.n_states
    M = scipy.linalg.expm(np.block([[bundle.A, bundle.B], [np.zeros((3, n + 3))]]) * dt)
    Ad, Bd = M[:n, :n], M[:n, n:]
    G = bundle.C @ bundle.E
    off3 = np.asarray(bundle.offset, dtype=float)[:3]
    g0 = bundle.C @ bundle.e0 + off3
    v = np.linalg.solve(G, np.asarray(p0, dtype=float) - g0)
    x = bundle.E @ v + bundle.e0
    py = Governor(bundle, circulation=circulation)
    cg = CGovernor(bundle, lib, circulation=circulation)
    cf = None if lib_float is None else CGovernor(bundle, lib_float, circulation=circulation)
    py.reset(v)
    cg.reset(v)
    if cf is not None:
        cf.reset(v)
    cyl_names, moving_now, evading, obstacles, ev_bad, dvf_max = [], [], [], [], 0, 0.0
    requests, events = dict(requests), dict(events)
    p_des = np.asarray(requests.get(0, p0), dtype=float)
    dv_max, st_bad, up_bad, cell_bad = 0.0, 0, 0, 0
    updates, cells, positions, dmin, words = [], [], [], [], []
    statuses = dict.fromkeys(STATUS_NAMES, 0)
    names_c = {}
    first = None
    for k in range(steps):
        if k in requests:
            p_des = np.asarray(requests[k], dtype=float)
        p_true = bundle.C @ x + off3
        if k in events:
            ev = events[k]
            walls, cyls, tau = ev(p_true) if callable(ev) else ev
            s_py = py.update_geofence(walls=walls, cylinders=cyls, reaction_time=tau)
            s_c = cg.update_geofence(walls, cyls, reaction_time=tau)
            if cf is not None:
                cf.update_geofence(walls, cyls, reaction_time=tau)
            if not s_py.startswith("refused"):
                cyls = list(cyls)
                cyl_names = [c[2] if len(c) >= 3 else f"cylinder{i}" for i, c in enumerate(cyls)]
                moving_now = [(np.asarray(c[0], dtype=float), float(c[1])) for c in cyls
                              if len(c) == 4 and float(c[3]) > 0.0]
            updates.append(s_py)
            up_bad += s_py.split(":")[0] != s_c
        meas = np.concatenate([p_true, bundle.C @ (bundle.A @ x + bundle.B @ v)]) + noise * rng.standard_normal(6)
        v_py = py.step(meas, p_des, dt)
        v_c = cg.step(meas, p_des, dt)
        if cf is not None:
            dvf_max = max(dvf_max, float(np.max(np.abs(cf.step(meas, p_des, dt) - v_py))))
        d = py.diagnostics
        ms = cg.moving_state
        ev_c = cyl_names[ms["evading"]] if 0 <= ms["evading"] < len(cyl_names) else None
        evading.append(d.evading)
        obstacles.append(list(moving_now))
        ev_bad += (ev_c != d.evading or ms["evade_blocked"] != ("blocked by the static" in d.reason and d.evading is not None)
                   or ms["dt_over"] != ("outside the moving obstacles' guarantee" in d.reason))
        statuses[d.status] += 1
        st_bad += d.status != cg.status
        ds = cg.dynamic_state
        up_bad += (d.update or "") != ds["update"]
        words.append(d.update or "")
        cell_py = d.cell
        cells.append(cell_py)
        if bundle.cells:
            cell_c = None if ds["cell"] < 0 else bundle.cells[ds["cell"]].name
            cell_bad += cell_py != cell_c
        names_c[k] = ds["m"]
        dv_max = max(dv_max, float(np.max(np.abs(v_py - v_c))))
        if first is None and (dv_max > 1e-9 or st_bad or up_bad or cell_bad or ev_bad):
            first = {"step": k, "python": {"status": d.status, "update": d.update, "reason": d.update_reason,
                                           "pending": d.pending, "v": v_py.tolist(), "evading": d.evading,
                                           "step_reason": d.reason},
                     "c": {"status": cg.status, **ds, **ms, "v": v_c.tolist()}}
        v = v_py
        x = Ad @ x + Bd @ v
        positions.append(bundle.C @ x + off3)
        mg = py.margins
        dmin.append(float(np.min(mg.distance(positions[-1]))) if mg.n_constraints else math.inf)
    return {"max_abs_dv": dv_max, "status_mismatches": st_bad, "update_mismatches": up_bad,
            "cell_mismatches": cell_bad, "updates": updates, "statuses": statuses, "cells": cells,
            "positions": np.array(positions), "in_force_min_distance": np.array(dmin), "first_divergence": first,
            "update_words": words, "evading_mismatches": ev_bad, "evading": evading, "obstacles": obstacles,
            "float_max_abs_dv": dvf_max}


def random_update_events(rng, bundle, steps: int, n_updates: int = 3, refused: bool = True) -> dict:
    """Random updates at random steps for :func:`fly_dynamic`: walls (horizontal normals, or any
    normal when the bundle certifies ``wall/any``) and static cylinders drawn -0.3 to 1.5 m from the position at that moment, so some are satisfied at once
    and some are pending; with ``refused``, malformed or uncertified ones too (a ceiling with
    only horizontal walls certified, a zero normal, NaN, a radius <= 0, a negative speed or
    reaction time)."""
    any_normal = any(f.kind == "wall" and f.normals == "any" for f in bundle.families)
    at = sorted(int(k) for k in rng.choice(np.arange(10, steps - 10), size=n_updates, replace=False))
    events = {}
    for k in at:
        seed = int(rng.integers(1 << 30))

        def make(p, seed=seed):
            r = np.random.default_rng(seed)
            if refused and r.random() < 0.25:
                bad = [([], [((0.0, 0.0), -0.1)], 0.0), ([((0.0, 0.0, 0.0), 1.0)], [], 0.0),
                       ([((1.0, np.nan, 0.0), 1.0)], [], 0.0), ([], [((1.0, 1.0), 0.1, "o", -1.0)], 0.1),
                       ([], [], -0.5)]
                if not any_normal:
                    bad.append(([((0.0, 0.0, 1.0), 3.0)], [], 0.0))
                return bad[int(r.integers(len(bad)))]
            walls, cyls = [], []
            for i in range(int(r.integers(0, 4))):
                nrm = r.normal(size=3)
                nrm[2] = nrm[2] * 0.5 if any_normal and r.random() < 0.5 else 0.0
                nrm /= np.linalg.norm(nrm)
                walls.append((nrm * float(r.uniform(0.5, 2.0)), 0.0, f"w{i}"))
                scale = float(np.linalg.norm(walls[-1][0]))
                walls[-1] = (walls[-1][0], scale * float(r.uniform(-0.3, 1.5) - nrm @ p), f"w{i}")
            for i in range(int(r.integers(0 if walls else 1, 3))):
                a = r.uniform(0, 2 * np.pi)
                rad = float(r.uniform(0.05, 0.3))
                o = p[:2] + (rad + float(r.uniform(-0.3, 1.5))) * np.array([np.cos(a), np.sin(a)])
                cyls.append((o, rad, f"c{i}"))  # static (moving obstacles: tests/erg/test_c_moving.py)
            return walls, cyls, float(r.choice([0.0, 0.1, 0.25]))

        events[k] = make
    return events


def random_room(rng):
    """A random L- or U-shaped room of 2 or 3 overlapping box cells (corridors 1.2-2 m wide),
    with a start in the first cell and a request in the last; the geofence (paper frame)."""
    from sysid.certification.geofence import parse_geofence

    w = float(rng.uniform(1.2, 2.0))
    L = float(rng.uniform(3.0, 5.0))
    cells = [{"name": "a", "min": [-1.0, -w / 2, -2.5], "max": [L, w / 2, 0.0]},
             {"name": "b", "min": [L - w, -w / 2, -2.5], "max": [L, L, 0.0]}]
    u = rng.random() < 0.5
    if u:
        cells.append({"name": "c", "min": [-1.0, L - w, -2.5], "max": [L, L, 0.0]})
    fence = parse_geofence({"family": [{"kind": "wall", "normals": "any"}, {"kind": "cylinder"}],
                            "cell": cells, "start": [0.0, 0.0, -1.0]}, toml_layout=True)
    goal = [0.0, L - w / 2, -1.0] if u else [L - w / 2, L - 0.5, -1.0]
    return fence, np.array(goal), "U" if u else "L"


def run_dynamic_equivalence(n_flights: int, n_rooms: int, seed: int, lib, steps: int = 1200) -> dict:
    """:func:`fly_dynamic` on random bundles with random updates (half 6-state, half 9-state; walls
    of horizontal or any normal, static cylinders, refused updates) and on random L/U rooms (a
    request in the last cell, then one outside every cell, then a pillar update).  Worst of
    every comparison, and what was exercised."""
    from sysid.certification.families import with_families
    from sysid.deploy.inprocess import certified_bundle

    rng = np.random.default_rng(seed)
    worst = {"max_abs_dv": 0.0, "status_mismatches": 0, "update_mismatches": 0, "cell_mismatches": 0,
             "flights_diverged": 0}
    words = dict.fromkeys(["ok", "pending", "refused"], 0)
    switches, total = 0, 0

    def add(res):
        nonlocal total
        for key in ("status_mismatches", "update_mismatches", "cell_mismatches"):
            worst[key] += res[key]
        worst["max_abs_dv"] = max(worst["max_abs_dv"], res["max_abs_dv"])
        worst["flights_diverged"] += res["first_divergence"] is not None
        total += len(res["cells"])

    for k in range(n_flights):
        states = 6 if k % 2 == 0 else 9
        base, p0 = random_bundle(rng, states)
        base = dataclasses.replace(base, kappa=float(rng.uniform(1.0, 8.0)))
        b = with_families(base, families=("wall/horizontal", "cylinder") if k % 4 < 2 else ("wall/any", "cylinder"))
        reqs = {0: p0 + rng.uniform(-1.5, 1.5, 3) * [1, 1, 0.2], steps // 2: p0}
        res = fly_dynamic(b, lib, p0=p0, requests=reqs, steps=steps, noise=1e-3, seed=k,
                          events=random_update_events(rng, b, steps, n_updates=4),
                          circulation=0.7 if k % 3 == 0 else 0.0)
        add(res)
        for u in res["updates"]:
            words[u.split(":")[0]] += 1
    shapes = {"L": 0, "U": 0}
    for k in range(n_rooms):
        fence, goal, shape = random_room(rng)
        shapes[shape] += 1
        b = with_families(certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=()),
                          families=("wall/any", "cylinder"), cells=fence.cells)
        n = 3 * steps
        res = fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: goal, 2 * steps: [9.0, 9.0, -1.0]},
                          steps=n, noise=1e-3, seed=1000 + k,
                          events={int(2.5 * steps): ([], [((0.5, 0.0), 0.1, "pillar")], 0.0)})
        add(res)
        cells = [c for c in res["cells"] if c is not None]
        switches += sum(a != b2 for a, b2 in zip(cells, cells[1:]))
    return {"flights": n_flights, "rooms": shapes, "steps": total, **worst, "update_statuses": words,
            "cell_switches": switches}


def run_moving_equivalence(n_flights: int, seed: int, lib, lib_float=None, steps: int = 960) -> dict:
    """:func:`fly_dynamic` with a moving obstacle (the pacing rule) on the appendix model: per flight
    an obstacle (radius 0.15 m) first seen 1.5 m from the hovering drone heads at it (missing by up to
    0.3 m) for 3 m at 0.25-3 x the proved speed bound, fixes every 0.1 s (tau = 0.1 s) with the
    bundle's wall given again each time; every third flight also has random static updates (pending
    and applied) meanwhile, every fifth a request 1 m away.  Worst of every comparison, what was
    exercised, and the float build's largest ``|v_f - v_py|``."""
    from sysid.certification.families import with_families
    from sysid.certification.moving import speed_bound
    from sysid.deploy.inprocess import PAPER_WALL, certified_bundle

    rng = np.random.default_rng(seed)
    b = with_families(certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=(PAPER_WALL,)),
                      families=("wall/horizontal", "cylinder"))
    tau, radius = 0.1, 0.15
    bound = speed_bound(b, tau, sighting=1.5, radius=radius)
    worst = {"max_abs_dv": 0.0, "status_mismatches": 0, "update_mismatches": 0, "evading_mismatches": 0,
             "flights_diverged": 0, "float_max_abs_dv": 0.0}
    words = dict.fromkeys(["ok", "pending", "refused"], 0)
    total, evading, statuses = 0, 0, dict.fromkeys(STATUS_NAMES, 0)
    wall = [(PAPER_WALL.c, PAPER_WALL.d, PAPER_WALL.name)]
    for k in range(n_flights):
        speed = float(rng.uniform(0.25, 3.0)) * bound
        a = rng.uniform(0, 2 * np.pi)
        start = 1.5 * np.array([np.cos(a), np.sin(a)])
        aim = rng.uniform(-0.3, 0.3, 2)
        head = (aim - start) / np.linalg.norm(aim - start)
        statics = random_update_events(rng, b, steps, n_updates=3, refused=True) if k % 3 == 0 else {}
        at = sorted(statics)
        events = {}
        for j in range(0, steps, 12):
            src = max((s for s in at if s <= j), default=None)

            def ev(p, j=j, src=src, start=start, head=head, speed=speed):
                walls, cyls = (wall, [])
                if src is not None:
                    walls, cyls, _ = statics[src](p)
                o = start + head * speed * min(j / 120.0, 3.0 / speed)
                return walls, [*cyls, (o, radius, "person", speed)], tau

            events[j] = ev
        req = [0.0, 0.0, -1.0] if k % 5 else [float(np.cos(a + 2)), float(np.sin(a + 2)), -1.0]
        res = fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: req}, steps=steps, events=events,
                          noise=1e-3, seed=k, lib_float=lib_float)
        for key in ("status_mismatches", "update_mismatches", "evading_mismatches"):
            worst[key] += res[key]
        worst["max_abs_dv"] = max(worst["max_abs_dv"], res["max_abs_dv"])
        worst["float_max_abs_dv"] = max(worst["float_max_abs_dv"], res["float_max_abs_dv"])
        worst["flights_diverged"] += res["first_divergence"] is not None
        total += steps
        evading += sum(e is not None for e in res["evading"])
        for name, count in res["statuses"].items():
            statuses[name] += count
        for u in res["updates"]:
            words[u.split(":")[0]] += 1
    if lib_float is None:
        worst.pop("float_max_abs_dv")
    return {"flights": n_flights, "steps": total, "speed_bound_m_s": bound, **worst, "steps_evading": evading,
            "statuses": statuses, "update_statuses": words}
