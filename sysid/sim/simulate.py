"""Simulate one flight: the plant integrated by fixed-step RK4 with mocap sampling on top.

Time line (all from the start of the flight, ``t = 0`` at ``EPOCH_NS``)::

    integration grid  t_i = i h,  h = 1 / (rate_hz * substeps)
    mocap frame k     nominal k / rate_hz, sampled at s_k = k / rate_hz + jitter_k

The truth is the state AT the sampling instant ``s_k`` (reached by one RK4
step from the nearest grid point), and ``t_ns[k]`` is ``s_k`` in nanoseconds,
so truth and measurement are simultaneous.  The reference applied to the PD
loop is held constant over each integration step.  With an input latency
``L`` each published setpoint (or governor output) reaches the loop ``L`` s
after it was sent, from the first integration step at or after that time.

A :class:`~sysid.sim.trajectories.TrajectoryProgram` is published at
``ref_rate_hz`` as position, velocity and acceleration setpoints sampled from
the curve; the onboard law feeds the velocity (and, with
``acceleration_feedforward``, the acceleration) forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from sysid.sim import mocap as _mocap
from sysid.sim.flight import EPOCH_NS, Flight
from sysid.sim.mocap import MocapParams
from sysid.sim.programs import ReferenceProgram
from sysid.sim.quadrotor import QuadrotorParams, attitude_command, make_stepper, pd_force
from sysid.sim.trajectories import TrajectoryProgram

Governor = Callable[[float, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def _initial_state(x0, plant: QuadrotorParams, v0, v_ref=None, a_ref=None) -> list[float]:
    if x0 is None:
        x = np.zeros(6)
    else:
        x = np.asarray(x0, dtype=float).reshape(-1)
        if x.size not in (6, 10) or not np.all(np.isfinite(x)):
            raise ValueError(
                f"x0 must be 6 finite numbers [p (m), p_dot (m/s)] or 10 with a quaternion, got {x0!r}"
            )
    if x[2] > 0:
        raise ValueError(f"x0 starts below the ground: z = {x[2]} > 0 (z points down)")
    if x.size == 10:
        q = x[6:] / np.linalg.norm(x[6:])
    elif plant.attitude_tau == 0:
        q = attitude_command(pd_force(plant, x[:3], x[3:6], v0, v_ref, a_ref))
    else:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    return [float(a) for a in np.concatenate([x[:6], q])]


def _published_reference(program: ReferenceProgram, duration: float, ref_rate_hz):
    """Setpoint publisher: every switch plus a periodic re-publication at ``ref_rate_hz``."""
    times = program.times[program.times <= duration]
    if ref_rate_hz:
        if not ref_rate_hz > 0:
            raise ValueError(f"ref_rate_hz must be positive or None, got {ref_rate_hz!r}")
        periodic = np.arange(int(math.floor(duration * ref_rate_hz + 1e-9)) + 1) / float(ref_rate_hz)
        times = np.concatenate([times, periodic])
    times = np.sort(times)
    values = program.at(times)  # on the exact times: a message at a switch carries the new setpoint
    t_ns = np.rint(times * 1e9).astype(np.int64)
    last = np.r_[t_ns[1:] != t_ns[:-1], True]  # of messages stamped alike, the latest value stands
    return EPOCH_NS + t_ns[last], values[last]


def _published_trajectory(program: TrajectoryProgram, duration: float, ref_rate_hz):
    """Trajectory setpoints sampled at ``ref_rate_hz``: times [s] and (m, 3) p, v, a."""
    if not (ref_rate_hz and ref_rate_hz > 0):
        raise ValueError(f"a trajectory needs a positive setpoint rate ref_rate_hz [Hz], got {ref_rate_hz!r}")
    times = np.arange(int(math.floor(duration * ref_rate_hz + 1e-9)) + 1) / float(ref_rate_hz)
    return (times, *program.sample(times))


def _checked(program, plant, mocap, duration, governor, substeps, latency) -> tuple[int, float, float]:
    """The arguments of :func:`simulate` checked; ``substeps``, ``duration`` [s] and ``latency`` [s] as used."""
    if not isinstance(program, (ReferenceProgram, TrajectoryProgram)):
        raise TypeError(f"program must be a ReferenceProgram or TrajectoryProgram, got {type(program).__name__}")
    if not isinstance(plant, QuadrotorParams):
        raise TypeError(f"plant must be a QuadrotorParams, got {type(plant).__name__}")
    if not isinstance(mocap, MocapParams):
        raise TypeError(f"mocap must be a MocapParams, got {type(mocap).__name__}")
    substeps = int(substeps)
    if substeps < 1 or mocap.rate_hz * substeps < 1000.0:
        raise ValueError(
            f"substeps={substeps} at {mocap.rate_hz} Hz gives an integration rate below 1 kHz"
        )
    duration = program.end if duration is None else float(duration)
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration must be positive [s], got {duration!r}")
    if governor is not None and not callable(governor):
        raise TypeError(f"governor must be callable, got {type(governor).__name__}")
    latency = float(latency)
    if not (latency >= 0 and math.isfinite(latency)):
        raise ValueError(f"latency must be >= 0 [s], got {latency!r}")
    return substeps, duration, latency


@dataclass(frozen=True)
class _Frames:
    """The mocap frames on the integration grid.

    Attributes
    ----------
    n : int, frames;  substeps : int, RK4 steps per frame;  h : float, integration step [s]
    draws : the mocap's random draws (:func:`sysid.sim.mocap.draw`)
    sample_s : list of float, each frame's sampling instant [s];  grid_of : list of int, its grid point
    t_ns : ndarray (n,) int64, the sampling instants [ns]
    """

    n: int
    substeps: int
    h: float
    draws: object
    sample_s: list
    grid_of: list
    t_ns: np.ndarray


def _frames(mocap: MocapParams, duration: float, substeps: int, seed: int) -> _Frames:
    rate = float(mocap.rate_hz)
    n = int(math.floor(duration * rate + 1e-9)) + 1
    h = 1.0 / (rate * substeps)
    draws = _mocap.draw(mocap, n, np.random.SeedSequence(seed))
    nominal = np.arange(n) / rate
    sample_t = nominal + draws.jitter_s
    grid_of = (np.arange(n) * substeps + np.rint(draws.jitter_s / h).astype(np.int64)).tolist()
    t_ns = EPOCH_NS + np.rint(sample_t * 1e9).astype(np.int64)
    return _Frames(n, substeps, h, draws, sample_t.tolist(), grid_of, t_ns)


class _Setpoints:
    """An ungoverned flight's loop input: the program's setpoints (a trajectory's ``[p, v, a]`` rows
    sampled at ``ref_rate_hz``), each in force from the first integration step at or after its
    time plus the latency; ``applied`` (n, 3) records the setpoint at each frame."""

    requested = None

    def __init__(self, program, duration: float, ref_rate_hz, latency: float, frames: _Frames):
        self.program, self.duration, self.ref_rate_hz = program, duration, ref_rate_hz
        self.feedforward = isinstance(program, TrajectoryProgram)
        if self.feedforward:
            self.published = _published_trajectory(program, duration, ref_rate_hz)
            times, rows = self.published[0], np.hstack(self.published[1:])
        else:
            times, rows = program.times, program.positions
        self.steps = np.ceil((times + latency) / frames.h - 1e-6).astype(np.int64).tolist() + [-1]
        self.values = [tuple(r) for r in rows.tolist()]
        self.next = 0
        self.applied = np.empty((frames.n, 3))

    def initial_reference(self, x0):
        """The setpoint (and feed-forward velocity, acceleration) the flight starts in."""
        if self.feedforward:
            return tuple(a[0] for a in self.published[1:])
        return self.program.positions[0], None, None

    def first(self, state):
        return self.values[0]

    def in_force(self, i: int, v):
        """The setpoint in force at integration step ``i``, ``v`` that of the step before."""
        while self.steps[self.next] == i:
            v = self.values[self.next]
            self.next += 1
        return v

    def next_change(self, i: int):
        """The first step after ``i`` whose setpoint :meth:`in_force` may change (inf: none)."""
        step = self.steps[self.next]
        return step if step > i else math.inf

    def frame(self, k: int, s, ref_s, dt: float, i: int, v):
        self.applied[k] = ref_s[:3]
        return v

    def measured(self, truth: np.ndarray, mocap: MocapParams, draws):
        return _mocap.measure(truth[:, :3], truth[:, 6:], draws, orientation=mocap.orientation)

    def reference_topic(self, frames: _Frames):
        """``ref_t_ns``, ``ref_position``, ``ref_velocity``, ``ref_acceleration`` of the flight."""
        if self.feedforward:
            pub_s, pub_p, pub_v, pub_a = self.published
            return EPOCH_NS + np.rint(pub_s * 1e9).astype(np.int64), pub_p, pub_v, pub_a
        return (*_published_reference(self.program, self.duration, self.ref_rate_hz), None, None)


class _GovernorInLoop:
    """A governed flight's loop input: the governor, called at every frame on what the mocap saw, and
    its output ``v``, in force from the first integration step after the frame's sampling instant
    (with a latency, from the first at or after it plus the latency).  ``applied``, ``requested``
    (n, 3) record ``v`` and the program's ``p_des`` at each frame."""

    feedforward = False

    def __init__(self, governor: Governor, program, mocap: MocapParams, latency: float, frames: _Frames):
        self.governor, self.program, self.latency, self.frames = governor, program, latency, frames
        self.measure_frame = _mocap.FrameMeasurer(frames.draws, orientation=mocap.orientation)
        self.seen_p, self.seen_q = np.empty((frames.n, 3)), np.empty((frames.n, 4))
        self.applied, self.requested = np.empty((frames.n, 3)), np.empty((frames.n, 3))
        self.queue = []  # with latency: (first step, v) not yet in force
        self.pending = None  # without: v in force from the next step
        # a step program's requests at every frame, looked up at once (the same rows as one by one)
        self.p_des = program.at(np.asarray(frames.sample_s)) if isinstance(program, ReferenceProgram) else None

    def initial_reference(self, x0):
        return (np.zeros(3) if x0 is None else np.asarray(x0, dtype=float).reshape(-1)[:3]), None, None

    def first(self, state):
        return tuple(state[:3])  # the initial position, until the governor's first output

    def in_force(self, i: int, v):
        if self.pending is not None:
            v, self.pending = self.pending, None
        while self.queue and self.queue[0][0] <= i:
            v = self.queue.pop(0)[1]
        return v

    def next_change(self, i: int):
        """The first step after ``i`` whose reference :meth:`in_force` may change (inf: none)."""
        if self.pending is not None:
            return i + 1
        return self.queue[0][0] if self.queue else math.inf

    def frame(self, k: int, s, ref_s, dt: float, i: int, v_active):
        """Measure frame ``k`` (truth ``s``), call the governor; the reference in force after it."""
        t = self.frames.sample_s[k]
        p_meas, q_meas = self.measure_frame(k, s[:3], s[6:])
        self.seen_p[k], self.seen_q[k] = p_meas, q_meas
        p_des = self.program.at(t) if self.p_des is None else self.p_des[k]
        self.requested[k] = p_des
        v = np.asarray(self.governor(t, p_meas, q_meas, p_des.copy()), dtype=float)
        values = tuple(v.tolist()) if v.shape == (3,) else ()
        if len(values) != 3 or not all(map(math.isfinite, values)):
            raise ValueError(f"governor returned {v!r} at t = {t:.4f} s; expected 3 finite numbers")
        self.applied[k] = v
        if self.latency > 0:
            first = int(math.ceil((t + self.latency) / self.frames.h - 1e-6))
            if first <= i:
                return values
            self.queue.append((first, values))
        elif dt <= 0:
            return values
        else:
            self.pending = values
        return v_active

    def measured(self, truth: np.ndarray, mocap: MocapParams, draws):
        return self.seen_p, self.seen_q  # exactly what the governor saw

    def reference_topic(self, frames: _Frames):
        return frames.t_ns.copy(), self.applied.copy(), None, None


def _integrate(state: list, step, frames: _Frames, loop, ideal: bool) -> np.ndarray:
    """Fixed-step RK4 over the grid, the reference of each step held; the truth (n, 10)
    ``[p, p_dot, q]`` of every frame at its sampling instant (``ideal``: the attitude is algebraic,
    refreshed at the frame).  Between two frames, and two changes of the reference the loop
    announces (``loop.next_change``), the steps run without asking the loop."""
    n, h, grid_of, sample_s = frames.n, frames.h, frames.grid_of, frames.sample_s
    truth = []
    v_active = loop.first(state)
    last_ref = v_active
    k, i = 0, 0
    while True:
        v_active = loop.in_force(i, v_active)
        t_i = i * h
        while k < n and grid_of[k] == i:
            dt = sample_s[k] - t_i
            ref_s = v_active if dt >= 0 else last_ref
            s = step(state, ref_s, t_i, dt) if (dt != 0 or ideal) else state
            truth.append(s)
            v_active = loop.frame(k, s, ref_s, dt, i, v_active)
            k += 1
        if k == n:
            break
        stop = max(i + 1, min(grid_of[k], loop.next_change(i)))
        state = step(state, v_active, t_i)
        for j in range(i + 1, stop):
            state = step(state, v_active, j * h)
        last_ref = v_active
        i = stop
    return np.array(truth, dtype=float)


def _meta(program, plant: QuadrotorParams, mocap: MocapParams, frames: _Frames, *, seed, duration, x0,
          governed: bool, ref_rate_hz, latency: float, feedforward: bool) -> dict:
    """The flight's ``meta``: what it was simulated from, and the truth of the mocap's freezes."""
    mocap_meta = mocap.to_dict()
    mocap_meta["freezes"] = _mocap.freeze_runs(frames.draws.frozen)
    mocap_meta["frozen_frames"] = int(frames.draws.frozen.sum())
    return {
        "scenario": None,
        "seed": int(seed),
        "plant": plant.to_dict(),
        "mocap": mocap_meta,
        "program": program.to_dict(),
        "duration": duration,
        "x0": None if x0 is None else np.asarray(x0, dtype=float).reshape(-1).tolist(),
        "governed": governed,
        "ref_rate_hz": None if (governed or not ref_rate_hz) else float(ref_rate_hz),
        "latency_s": latency,
        "feedforward": {
            "velocity": feedforward,
            "acceleration": feedforward and plant.acceleration_feedforward > 0,
        },
        "integrator": {"method": "rk4", "substeps": frames.substeps, "step_s": frames.h},
        "epoch_ns": EPOCH_NS,
        "frame": "ned",
    }


def simulate(
    program: ReferenceProgram | TrajectoryProgram,
    plant: QuadrotorParams = QuadrotorParams(),
    mocap: MocapParams = MocapParams(),
    seed: int = 0,
    duration: float | None = None,
    x0=None,
    governor: Governor | None = None,
    ref_rate_hz: float | None = 10.0,
    substeps: int = 10,
    latency: float = 0.0,
) -> Flight:
    """Fly ``program`` and record what the motion capture saw, beside the truth.

    Parameters
    ----------
    program : ReferenceProgram (position steps) or TrajectoryProgram (trajectory
        setpoints with velocity and acceleration feed-forward), the requested
        setpoints ``p_des(t)`` [m]
    plant : QuadrotorParams
    mocap : MocapParams
    seed : int, seeds every random draw (jitter, noise, occlusions)
    duration : float, flight length [s]; default ``program.end``
    x0 : (6,) ``[p (m), p_dot (m/s)]`` or (10,) with a quaternion; default at rest
        on the ground at the origin, level
    governor : callable ``governor(t [s], p_meas (3,), q_meas (4,), p_des (3,)) -> v (3,)``,
        called at every mocap frame (``p_meas``/``q_meas`` NaN when occluded);
        ``v`` is held until the next frame, from the first integration step
        after the frame's sampling instant.  Before the first call the loop
        holds the initial position.
    ref_rate_hz : float or None, periodic re-publication rate of the reference
        topic [Hz] (ungoverned flights; None = only at switches); the setpoint
        rate of a trajectory (required)
    substeps : int, RK4 steps per mocap frame (``rate_hz * substeps >= 1000``)
    latency : float, transport delay of every setpoint (or governor output)
        into the loop [s], e.g. radio and ground-station latency; recorded as
        ``meta['latency_s']``

    Returns
    -------
    Flight
        Without a governor, ``ref_t_ns``/``ref_position`` is the setpoint
        topic and ``truth_reference`` the setpoint applied at each frame.
        With a governor, ``truth_reference``, ``ref_position`` (at ``ref_t_ns
        = t_ns``) hold the governor's output ``v`` of each frame and
        ``requested`` the program's ``p_des``.  A trajectory flight also
        publishes ``ref_velocity`` and ``ref_acceleration``.  The truth of the
        mocap's freezes is ``meta['mocap']['freezes']`` (see
        :func:`sysid.sim.mocap.freeze_mask`).
    """
    substeps, duration, latency = _checked(program, plant, mocap, duration, governor, substeps, latency)
    frames = _frames(mocap, duration, substeps, seed)
    if governor is None:
        loop = _Setpoints(program, duration, ref_rate_hz, latency, frames)
    else:
        loop = _GovernorInLoop(governor, program, mocap, latency, frames)
    state = _initial_state(x0, plant, *loop.initial_reference(x0))
    step = make_stepper(plant, frames.h, feedforward=loop.feedforward)
    truth = _integrate(state, step, frames, loop, ideal=plant.attitude_tau == 0)
    truth[:, 6:] = _mocap.canonical(truth[:, 6:])
    position, quaternion = loop.measured(truth, mocap, frames.draws)
    ref_t_ns, ref_position, ref_velocity, ref_acceleration = loop.reference_topic(frames)
    meta = _meta(program, plant, mocap, frames, seed=seed, duration=duration, x0=x0, governed=governor is not None,
                 ref_rate_hz=ref_rate_hz, latency=latency, feedforward=loop.feedforward)
    return Flight(
        t_ns=frames.t_ns,
        position=position,
        quaternion=quaternion,
        ref_t_ns=ref_t_ns,
        ref_position=ref_position,
        truth_position=truth[:, :3].copy(),
        truth_velocity=truth[:, 3:6].copy(),
        truth_quaternion=truth[:, 6:].copy(),
        truth_reference=loop.applied,
        meta=meta,
        requested=loop.requested,
        ref_velocity=ref_velocity,
        ref_acceleration=ref_acceleration,
    )
