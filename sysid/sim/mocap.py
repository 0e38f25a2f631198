"""Motion-capture sampling: frame times with jitter, measurement noise, occlusion gaps, frozen frames.

Every random draw of a flight is made up front from an explicit generator, so
the same seed gives the same draws whatever the plant does (and a governor in
the loop sees exactly the measurements that end up in the log).  Speed-dependent
dropouts (the body lost on fast edges) are the one thing the truth decides: their
draws are made up front too, and a draw turns into a dropout only on a frame where
the body moves faster than ``edge_dropout_speed``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from sysid.data.frames import canonical, quat_multiply  # noqa: F401  (re-exported for the simulator)


@dataclass(frozen=True)
class MocapParams:
    """Motion-capture settings (OptiTrack-like defaults).

    Parameters
    ----------
    rate_hz : float, frame rate [Hz]
    position_noise_std : float, white Gaussian noise per axis [m]
    attitude_noise_std : float, white noise per axis of a small body rotation [rad]
    dropout_probability : float in [0, 1), long-run fraction of occluded frames
    dropout_mean_gap : float >= 1, mean length of an occlusion gap [frames]
    timestamp_jitter_std_ns : float, std of the frame-time jitter [ns]; it is
        clipped to +-0.45 frame so timestamps stay strictly increasing
    orientation : bool, the system reports an attitude; False = position only
        (the measured quaternion is all NaN)
    freeze_probability : float in [0, 1), probability per tracked frame that
        the system loses the body and, as NatNet and VRPN do, repeats the last
        pose bit for bit until it finds it again (the true pose then resumes:
        a jump)
    freeze_frames : (int, int), shortest and longest freeze [frames], lengths
        uniform in between (inclusive); at 100 Hz, (3, 20) is up to 0.2 s
    edge_dropout_probability : float in [0, 1), probability per frame, on frames where
        the true body moves faster than ``edge_dropout_speed``, that the mocap loses it
        (markers blurred or occluded on a fast edge) for a whole dropout
    edge_dropout_speed : float > 0, speed above which such dropouts can start [m/s]
        (from the true positions of consecutive frames)
    edge_dropout_frames : (int, int), shortest and longest such dropout [frames], lengths
        uniform in between (inclusive); at 100 Hz, (10, 30) is 0.1 to 0.3 s.  The body
        is seen for at least one frame between two of them.
    """

    rate_hz: float = 120.0
    position_noise_std: float = 1e-3
    attitude_noise_std: float = 2e-3
    dropout_probability: float = 0.0
    dropout_mean_gap: float = 3.0
    timestamp_jitter_std_ns: float = 2e5
    orientation: bool = True
    freeze_probability: float = 0.0
    freeze_frames: tuple[int, int] = (3, 20)
    edge_dropout_probability: float = 0.0
    edge_dropout_speed: float = 0.5
    edge_dropout_frames: tuple[int, int] = (10, 30)

    def __post_init__(self):
        if not (self.rate_hz > 0 and math.isfinite(self.rate_hz)):
            raise ValueError(f"rate_hz must be positive [Hz], got {self.rate_hz!r}")
        for name in ("position_noise_std", "attitude_noise_std", "timestamp_jitter_std_ns"):
            value = getattr(self, name)
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        if not (0.0 <= self.dropout_probability < 1.0):
            raise ValueError(f"dropout_probability must be in [0, 1), got {self.dropout_probability!r}")
        if not (self.dropout_mean_gap >= 1.0):
            raise ValueError(f"dropout_mean_gap must be >= 1 frame, got {self.dropout_mean_gap!r}")
        if not isinstance(self.orientation, (bool, np.bool_)):
            raise ValueError(f"orientation must be True or False, got {self.orientation!r}")
        if not (0.0 <= self.freeze_probability < 1.0):
            raise ValueError(f"freeze_probability must be in [0, 1), got {self.freeze_probability!r}")
        lengths = tuple(self.freeze_frames) if np.ndim(self.freeze_frames) == 1 else ()
        if len(lengths) != 2 or any(int(n) != n for n in lengths) or not 1 <= lengths[0] <= lengths[1]:
            raise ValueError(f"freeze_frames must be two whole numbers 1 <= min <= max [frames], got {self.freeze_frames!r}")
        object.__setattr__(self, "freeze_frames", (int(lengths[0]), int(lengths[1])))
        if not (0.0 <= self.edge_dropout_probability < 1.0):
            raise ValueError(f"edge_dropout_probability must be in [0, 1), got {self.edge_dropout_probability!r}")
        if not (self.edge_dropout_speed > 0 and math.isfinite(self.edge_dropout_speed)):
            raise ValueError(f"edge_dropout_speed must be a positive speed [m/s], got {self.edge_dropout_speed!r}")
        lengths = tuple(self.edge_dropout_frames) if np.ndim(self.edge_dropout_frames) == 1 else ()
        if len(lengths) != 2 or any(int(n) != n for n in lengths) or not 1 <= lengths[0] <= lengths[1]:
            raise ValueError("edge_dropout_frames must be two whole numbers 1 <= min <= max [frames], "
                             f"got {self.edge_dropout_frames!r}")
        object.__setattr__(self, "edge_dropout_frames", (int(lengths[0]), int(lengths[1])))
        if self.dropout_probability > 0 and self._p_start() > 1.0:
            raise ValueError(
                f"dropout_probability {self.dropout_probability} is unreachable with mean gap "
                f"{self.dropout_mean_gap} frames; need p <= L / (L + 1)"
            )

    def _p_start(self) -> float:
        """P(visible -> occluded) of the two-state chain whose occluded fraction is the configured one."""
        p, b = self.dropout_probability, 1.0 / self.dropout_mean_gap
        return p * b / (1.0 - p)

    def to_dict(self) -> dict:
        """Plain JSON values; the speed-dependent dropout fields only when they are on."""
        edge = ("edge_dropout_probability", "edge_dropout_speed", "edge_dropout_frames")
        out = {k: float(v) for k, v in asdict(self).items()
               if k not in ("orientation", "freeze_frames", *edge)}
        out["orientation"] = bool(self.orientation)
        out["freeze_frames"] = list(self.freeze_frames)
        if self.edge_dropout_probability > 0:
            out.update(edge_dropout_probability=float(self.edge_dropout_probability),
                       edge_dropout_speed=float(self.edge_dropout_speed),
                       edge_dropout_frames=list(self.edge_dropout_frames))
        return out


@dataclass(frozen=True)
class MocapDraws:
    """The random part of ``n`` mocap frames.

    Attributes
    ----------
    jitter_s : ndarray (n,), sampling-time offset of each frame from its nominal time [s]
    position_noise : ndarray (n, 3), [m]
    attitude_noise : ndarray (n, 3), rotation vectors of the body-frame noise [rad]
    occluded : ndarray (n,), bool
    frozen : ndarray (n,), bool, frames that repeat the previous report bit for
        bit (whatever their occlusion); never the first frame, nor a frame just
        after an occluded one
    edge_start : ndarray (n,) bool or None, frames on which a speed-dependent dropout
        starts if the body is then faster than ``edge_step`` (None: no such dropouts)
    edge_frames : ndarray (n,) int or None, length of the dropout starting there [frames]
    edge_step : float, distance between the true positions of consecutive frames above
        which the body counts as fast [m] (``edge_dropout_speed / rate_hz``)
    """

    jitter_s: np.ndarray
    position_noise: np.ndarray
    attitude_noise: np.ndarray
    occluded: np.ndarray
    frozen: np.ndarray | None = None
    edge_start: np.ndarray | None = None
    edge_frames: np.ndarray | None = None
    edge_step: float = math.inf

    def __post_init__(self):
        if self.frozen is None:
            object.__setattr__(self, "frozen", np.zeros(self.occluded.shape, dtype=bool))

    def edge_dropouts(self, truth_position, index=slice(None)) -> np.ndarray:
        """Mask (k,) of the frames ``index`` lost to speed-dependent dropouts, for the true
        positions (k, 3) [m] of those frames (consecutive, in order)."""
        p = np.asarray(truth_position, dtype=float)
        lost = np.zeros(p.shape[0], dtype=bool)
        if self.edge_start is None or not p.shape[0]:
            return lost
        step = np.r_[0.0, np.sqrt(np.sum(np.diff(p, axis=0) ** 2, axis=1))]
        start, length = self.edge_start[index], self.edge_frames[index]
        k = 0
        for k0 in np.flatnonzero(start & (step > self.edge_step)):
            if k0 < k:
                continue  # inside a dropout, or the one frame seen after it
            lost[k0 : k0 + length[k0]] = True
            k = k0 + int(length[k0]) + 1
        return lost


def draw(params: MocapParams, n: int, seed) -> MocapDraws:
    """Draw jitter, noise and occlusions for ``n`` frames.

    Parameters
    ----------
    params : MocapParams
    n : int, number of frames
    seed : int or numpy.random.SeedSequence; each kind of draw has its own
        child stream, so e.g. enabling dropouts or freezes does not change the noise.
    """
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    g_jit, g_pos, g_att, g_drop, g_frz, g_edge = (np.random.default_rng(s) for s in ss.spawn(6))
    period = 1.0 / params.rate_hz
    jitter = g_jit.normal(0.0, params.timestamp_jitter_std_ns * 1e-9, n)
    jitter = np.clip(jitter, -0.45 * period, 0.45 * period)
    if n:
        jitter[0] = abs(jitter[0])  # never before the start of the flight
    pos = g_pos.normal(0.0, params.position_noise_std, (n, 3))
    att = g_att.normal(0.0, params.attitude_noise_std, (n, 3))
    occluded = np.zeros(n, dtype=bool)
    if params.dropout_probability > 0 and n:
        a, b = params._p_start(), 1.0 / params.dropout_mean_gap
        u = g_drop.random(n)
        state = u[0] < params.dropout_probability  # start in the stationary distribution
        for k in range(n):
            if k:
                state = (u[k] >= b) if state else (u[k] < a)
            occluded[k] = state
    frozen = np.zeros(n, dtype=bool)
    if params.freeze_probability > 0 and n:
        lo, hi = params.freeze_frames
        u = g_frz.random(n)
        lengths = g_frz.integers(lo, hi + 1, n)
        k = 1
        while k < n:
            if u[k] < params.freeze_probability and not occluded[k - 1]:
                frozen[k:k + lengths[k]] = True
                k += int(lengths[k]) + 1  # the true pose shows for at least one frame
            else:
                k += 1
    edge = {}
    if params.edge_dropout_probability > 0 and n:
        lo, hi = params.edge_dropout_frames
        edge = dict(edge_start=g_edge.random(n) < params.edge_dropout_probability,
                    edge_frames=g_edge.integers(lo, hi + 1, n),
                    edge_step=params.edge_dropout_speed / params.rate_hz)
    return MocapDraws(jitter, pos, att, occluded, frozen, **edge)


def freeze_runs(frozen) -> list[list[int]]:
    """Runs of True in ``frozen`` (n,) as ``[first frame, number of frames]`` pairs."""
    edges = np.diff(np.r_[0, np.asarray(frozen, dtype=np.int8), 0])
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [[int(a), int(b - a)] for a, b in zip(starts, stops)]


def freeze_mask(flight) -> np.ndarray:
    """Ground-truth mask (n,) of the frozen frames of a simulated ``flight``.

    True where the mocap repeated the previous frame's pose bit for bit (the
    last tracked frame before a freeze is not included), from
    ``flight.meta['mocap']['freezes']``.
    """
    mask = np.zeros(flight.n_samples, dtype=bool)
    for start, length in flight.meta["mocap"].get("freezes", []):
        mask[start:start + length] = True
    return mask


def rotvec_to_quat(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) [rad] -> unit quaternions (..., 4) [x, y, z, w]."""
    r = np.asarray(r, dtype=float)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    k = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([r * k, np.cos(half)], axis=-1)


def measure(truth_position, truth_quaternion, draws: MocapDraws, index=slice(None), orientation=True):
    """What the mocap reports for the true pose of frames ``index``.

    Parameters
    ----------
    truth_position : ndarray (k, 3) [m]
    truth_quaternion : ndarray (k, 4) [x, y, z, w]
    draws : MocapDraws
    index : slice or index array selecting the ``k`` consecutive frames in
        ``draws`` (a frozen frame repeats the frame before it in the selection)
    orientation : bool, False = position only (quaternion all NaN)

    Returns
    -------
    position : ndarray (k, 3), NaN rows where occluded (also by a speed-dependent
        dropout, :meth:`MocapDraws.edge_dropouts`), repeated rows where frozen
    quaternion : ndarray (k, 4), NaN rows where occluded, ``w >= 0``
    """
    p = np.asarray(truth_position, dtype=float) + draws.position_noise[index]
    q = quat_multiply(truth_quaternion, rotvec_to_quat(draws.attitude_noise[index]))
    q = canonical(q / np.linalg.norm(q, axis=-1, keepdims=True))
    occ = draws.occluded[index] | draws.edge_dropouts(truth_position, index)
    p[occ] = np.nan
    q[occ] = np.nan
    frozen = draws.frozen[index]
    if frozen.any():
        if frozen[0]:
            raise ValueError("measure: the first selected frame is frozen; include the frame before it")
        source = np.maximum.accumulate(np.where(frozen, 0, np.arange(frozen.size)))
        p, q = p[source], q[source]
    if not orientation:
        q = np.full_like(q, np.nan)
    return p, q


class FrameMeasurer:
    """Per-frame version of :func:`measure` in plain floats, for a governor in the loop.

    ``FrameMeasurer(draws)(k, p, q)`` returns the measured position (3,) and
    attitude (4,) of frame ``k`` for the true ``p`` (3 floats) and ``q``
    (4 floats); equal to :func:`measure` to rounding.  Frames are measured in
    order: a frozen frame repeats the previous call's answer, and a speed-dependent
    dropout starts from the true positions of this call and the previous one.
    """

    def __init__(self, draws: MocapDraws, orientation: bool = True):
        self._noise_p = draws.position_noise.tolist()
        self._noise_q = rotvec_to_quat(draws.attitude_noise).tolist()
        self._occluded = draws.occluded.tolist()
        self._frozen = draws.frozen.tolist()
        self._orientation = bool(orientation)
        self._last = None
        self._edge = None if draws.edge_start is None else (draws.edge_start.tolist(), draws.edge_frames.tolist(),
                                                             draws.edge_step)
        self._prev_p = None
        self._lost_until = 0  # frames < this are lost to a speed-dependent dropout (or the one seen after it)
        self._lost_stop = 0

    def _edge_lost(self, k: int, p) -> bool:
        prev, self._prev_p = self._prev_p, (float(p[0]), float(p[1]), float(p[2]))
        if self._edge is None:
            return False
        if k < self._lost_until:
            return k < self._lost_stop
        start, frames, step = self._edge
        if prev is None or not start[k]:
            return False
        if math.sqrt((p[0] - prev[0]) ** 2 + (p[1] - prev[1]) ** 2 + (p[2] - prev[2]) ** 2) <= step:
            return False
        self._lost_stop = k + frames[k]
        self._lost_until = self._lost_stop + 1
        return True

    def __call__(self, k: int, p, q) -> tuple[np.ndarray, np.ndarray]:
        lost = self._edge_lost(k, p)
        if self._frozen[k] and self._last is not None:
            return self._last[0].copy(), self._last[1].copy()
        out = (np.full(3, np.nan), np.full(4, np.nan)) if lost else self._measure(k, p, q)
        if not self._orientation:
            out = (out[0], np.full(4, np.nan))
        self._last = out
        return out[0].copy(), out[1].copy()

    def _measure(self, k: int, p, q) -> tuple[np.ndarray, np.ndarray]:
        if self._occluded[k]:
            return np.full(3, np.nan), np.full(4, np.nan)
        nx, ny, nz = self._noise_p[k]
        ax, ay, az, aw = q
        bx, by, bz, bw = self._noise_q[k]
        x = aw * bx + ax * bw + ay * bz - az * by
        y = aw * by - ax * bz + ay * bw + az * bx
        z = aw * bz + ax * by - ay * bx + az * bw
        w = aw * bw - ax * bx - ay * by - az * bz
        n = math.sqrt(x * x + y * y + z * z + w * w)
        if w < 0:
            n = -n
        return (
            np.array([p[0] + nx, p[1] + ny, p[2] + nz]),
            np.array([x / n, y / n, z / n, w / n]),
        )
