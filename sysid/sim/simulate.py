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
    trajectory = isinstance(program, TrajectoryProgram) and governor is None

    rate = float(mocap.rate_hz)
    n = int(math.floor(duration * rate + 1e-9)) + 1
    h = 1.0 / (rate * substeps)
    draws = _mocap.draw(mocap, n, np.random.SeedSequence(seed))
    nominal = np.arange(n) / rate
    sample_t = nominal + draws.jitter_s
    grid_of = (np.arange(n) * substeps + np.rint(draws.jitter_s / h).astype(np.int64)).tolist()
    t_ns = EPOCH_NS + np.rint(sample_t * 1e9).astype(np.int64)
    sample_s = sample_t.tolist()

    governed = governor is not None
    ff0 = (None, None)
    if governed:
        v0 = np.zeros(3) if x0 is None else np.asarray(x0, dtype=float).reshape(-1)[:3]
    elif trajectory:
        pub_s, pub_p, pub_v, pub_a = _published_trajectory(program, duration, ref_rate_hz)
        v0, ff0 = pub_p[0], (pub_v[0], pub_a[0])
    else:
        v0 = program.positions[0]
    state = _initial_state(x0, plant, v0, *ff0)
    step = make_stepper(plant, h, feedforward=trajectory)
    ideal = plant.attitude_tau == 0  # attitude is algebraic: refresh it at the frame

    if governed:  # the governor's outputs are the setpoints
        switch_step, prog_pos = [-1], []
    elif trajectory:
        switch_step = np.ceil((pub_s + latency) / h - 1e-6).astype(np.int64).tolist() + [-1]
        prog_pos = [tuple(r) for r in np.hstack([pub_p, pub_v, pub_a]).tolist()]
    else:
        switch_step = np.ceil((program.times + latency) / h - 1e-6).astype(np.int64).tolist() + [-1]
        prog_pos = [tuple(p) for p in program.positions.tolist()]
    next_switch = 0
    queue = []  # governed with latency: (first step, v) not yet in force
    if governed:
        v_active = tuple(state[:3])
    else:
        v_active = prog_pos[0]
    last_ref, pending = v_active, None

    truth = np.empty((n, 10))
    applied = np.empty((n, 3))
    requested = np.empty((n, 3)) if governed else None
    if governed:
        measure_frame = _mocap.FrameMeasurer(draws, orientation=mocap.orientation)
        seen_p, seen_q = np.empty((n, 3)), np.empty((n, 4))
    k, i = 0, 0
    while True:
        if governed:
            if pending is not None:
                v_active, pending = pending, None
            while queue and queue[0][0] <= i:
                v_active = queue.pop(0)[1]
        else:
            while switch_step[next_switch] == i:
                v_active = prog_pos[next_switch]
                next_switch += 1
        t_i = i * h
        while k < n and grid_of[k] == i:
            dt = sample_s[k] - t_i
            ref_s = v_active if dt >= 0 else last_ref
            s = step(state, ref_s, t_i, dt) if (dt != 0 or ideal) else state
            truth[k] = s
            if governed:
                p_meas, q_meas = measure_frame(k, s[:3], s[6:])
                seen_p[k], seen_q[k] = p_meas, q_meas
                p_des = program.at(sample_s[k])
                requested[k] = p_des
                v = np.asarray(governor(sample_s[k], p_meas, q_meas, p_des.copy()), dtype=float)
                if v.shape != (3,) or not np.all(np.isfinite(v)):
                    raise ValueError(
                        f"governor returned {v!r} at t = {sample_s[k]:.4f} s; expected 3 finite numbers"
                    )
                applied[k] = v
                if latency > 0:
                    first = int(math.ceil((sample_s[k] + latency) / h - 1e-6))
                    if first <= i:
                        v_active = tuple(v.tolist())
                    else:
                        queue.append((first, tuple(v.tolist())))
                elif dt <= 0:
                    v_active = tuple(v.tolist())
                else:
                    pending = tuple(v.tolist())
            else:
                applied[k] = ref_s[:3]
            k += 1
        if k == n:
            break
        state = step(state, v_active, t_i)
        last_ref = v_active
        i += 1

    truth[:, 6:] = _mocap.canonical(truth[:, 6:])
    if governed:  # log exactly what the governor saw
        position, quaternion = seen_p, seen_q
    else:
        position, quaternion = _mocap.measure(truth[:, :3], truth[:, 6:], draws, orientation=mocap.orientation)
    ref_velocity = ref_acceleration = None
    if governed:
        ref_t_ns, ref_position = t_ns.copy(), applied.copy()
    elif trajectory:
        ref_t_ns = EPOCH_NS + np.rint(pub_s * 1e9).astype(np.int64)
        ref_position, ref_velocity, ref_acceleration = pub_p, pub_v, pub_a
    else:
        ref_t_ns, ref_position = _published_reference(program, duration, ref_rate_hz)
    mocap_meta = mocap.to_dict()
    mocap_meta["freezes"] = _mocap.freeze_runs(draws.frozen)
    mocap_meta["frozen_frames"] = int(draws.frozen.sum())
    meta = {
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
            "velocity": trajectory,
            "acceleration": trajectory and plant.acceleration_feedforward > 0,
        },
        "integrator": {"method": "rk4", "substeps": substeps, "step_s": h},
        "epoch_ns": EPOCH_NS,
        "frame": "ned",
    }
    return Flight(
        t_ns=t_ns,
        position=position,
        quaternion=quaternion,
        ref_t_ns=ref_t_ns,
        ref_position=ref_position,
        truth_position=truth[:, :3].copy(),
        truth_velocity=truth[:, 3:6].copy(),
        truth_quaternion=truth[:, 6:].copy(),
        truth_reference=applied,
        meta=meta,
        requested=requested,
        ref_velocity=ref_velocity,
        ref_acceleration=ref_acceleration,
    )
