"""The memory-lean ingest paths compute what the plain ones compute.

- the velocity estimated axis by axis, with a measured mask, equals the three-axis
  smoother on the masked record (to rounding);
- the grid made in place in the frame arrays equals the grid made in new arrays;
- the dataset written without pandas reads back equal, and writing imports no pandas.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sysid.data import ingest, quality
from sysid.data.velocity import estimate_velocity, kalman_filter, rts_smoother

DT = 1.0 / 120.0
ROOT = Path(__file__).resolve().parents[3]


def _record(rng, n=2400):
    """20 s at 120 Hz (the three-axis smoother it is checked against steps sample by sample): single
    dropouts, a short gap and a longer one."""
    t = np.arange(n) * DT
    y = np.column_stack([np.sin(0.7 * t), 0.3 * np.cos(1.3 * t), -1.0 + 0.1 * t / t[-1]])
    y += rng.normal(scale=1e-3, size=y.shape)
    measured = np.ones(n, dtype=bool)
    measured[rng.choice(np.arange(20, n - 20), size=60, replace=False)] = False  # single dropouts
    measured[800:807] = False  # a short gap
    measured[1600:1630] = False  # a longer one
    return y, measured


@pytest.mark.parametrize("R", [1e-6, (1e-6, 4e-6, 2e-6)])
@pytest.mark.parametrize("method", ["smoother", "filter"])
def test_axis_by_axis_velocity_equals_the_three_axis_estimate(rng, R, method):
    y, measured = _record(rng)
    masked = np.where(measured[:, None], y, np.nan)
    joint = (rts_smoother if method == "smoother" else kalman_filter)(masked, DT, R=R, Q=0.01).velocity
    lean = estimate_velocity(y, DT, method=method, R=R, Q=0.01, measured=measured)
    np.testing.assert_allclose(lean, joint, rtol=0, atol=1e-12)
    # the mask is the same as NaN measurements, bit for bit
    np.testing.assert_array_equal(lean, estimate_velocity(masked, DT, method=method, R=R, Q=0.01))


def test_measured_mask_with_runs_and_its_shape_check(rng):
    y, measured = _record(rng)
    runs = [(0, 1000), (1100, 2400)]
    v = estimate_velocity(y, DT, runs=runs, measured=measured)
    assert np.isnan(v[1000:1100]).all() and np.isfinite(v[:1000]).all() and np.isfinite(v[1100:]).all()
    alone = estimate_velocity(y[1100:], DT, measured=measured[1100:])
    np.testing.assert_array_equal(v[1100:], alone)
    with pytest.raises(ValueError, match="measured must have shape"):
        estimate_velocity(y, DT, measured=measured[:-1])


def _frames(rng, n=200_000):
    rate = 100.0  # frame times on a whole-ns grid
    t = 1_700_000_000_000_000_000 + np.rint(np.arange(n) * (1e9 / rate)).astype(np.int64)
    pos = np.cumsum(rng.normal(scale=1e-3, size=(n, 3)), axis=0)
    pos[::1000, 0] = -0.0  # negative zeros become +0.0 on the grid either way
    quat = np.column_stack([rng.normal(scale=0.01, size=(n, 3)), np.ones(n)])
    return t, pos, quat, rate


def test_grid_in_place_equals_the_grid_in_new_arrays(rng):
    t, pos, quat, _ = _frames(rng)
    period = quality.nominal_period_ns(t)  # as ingest estimates it
    rate = 1e9 / period
    plain = ingest._grid(t, pos, quat, rate, period, 0.05)
    p2, q2 = pos.copy(), quat.copy()
    lean = ingest._grid(t, p2, q2, rate, period, 0.05, reuse=True)
    assert lean[0].size == t.size and lean[1] is p2 and lean[2] is q2  # made in place
    for a, b in zip(plain[:5], lean[:5]):
        assert a.dtype == b.dtype
        assert a.tobytes() == b.tobytes()  # bit for bit, signs of zeros included
    assert plain[5] == lean[5]
    # a stream with jitter is not on the grid: the arrays handed over are not used
    t_jit = t.copy()
    t_jit[10] += 1_000
    p3 = pos.copy()
    jit = ingest._grid(t_jit, p3, None, rate, period, 0.05, reuse=True)
    assert jit[1] is not p3
    np.testing.assert_array_equal(jit[1], ingest._grid(t_jit, pos, None, rate, period, 0.05)[1])


@pytest.mark.parametrize("block", [7, 64, 1 << 16])
def test_grid_does_not_depend_on_its_block_size(rng, monkeypatch, block):
    """Blocks of consecutive frames are read as slices, the others gathered (jitter, a dropped
    frame, an interpolated gap, a long gap): the same grid bit for bit at every block size,
    from row-major or column-major frames."""
    t, pos, quat, _ = _frames(rng, n=3000)
    t = t + rng.integers(-200_000, 200_000, t.size)  # 0.2 ms jitter
    keep = np.ones(t.size, dtype=bool)
    keep[[500, 1201, 1202]] = False  # dropped frames (interpolated)
    keep[2000:2010] = False  # 0.1 s: a long gap
    t, pos, quat = t[keep], pos[keep], quat[keep]
    period = quality.nominal_period_ns(t)
    whole = ingest._grid(t, pos, quat, 1e9 / period, period, 0.05)
    monkeypatch.setattr(ingest, "_BLOCK", block)
    blocked = ingest._grid(t, pos, quat, 1e9 / period, period, 0.05)
    by_column = ingest._grid(t, np.asfortranarray(pos), np.asfortranarray(quat), 1e9 / period, period, 0.05)
    for a, b, c in zip(whole[:5], blocked[:5], by_column[:5]):
        assert a.tobytes() == b.tobytes() == c.tobytes()  # nor on the memory layout of its input
    valid, interp = whole[3], whole[4]
    assert interp.any() and not valid.all()  # both kinds of gap are in the record
    assert np.all(np.signbit(whole[1][np.isfinite(whole[1])]) == (whole[1][np.isfinite(whole[1])] < 0))  # no -0.0
    norms = np.linalg.norm(whole[2][valid], axis=1)
    np.testing.assert_allclose(norms, 1.0, rtol=0, atol=1e-15)


def test_dataset_written_without_pandas_reads_back_equal(tmp_path):
    """Writing a dataset imports no pandas (the dataset write builds arrow columns from buffers)."""
    code = (
        "import sys, json\n"
        "from sysid.data.ingest import ingest_log\n"
        "ds = ingest_log('data/flight-01.mcap')\n"
        "before = 'pandas' in sys.modules\n"
        f"ds.save({str(tmp_path / 'ds')!r})\n"
        "print(json.dumps([before, 'pandas' in sys.modules]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [False, False]
    from sysid.data.dataset import Dataset

    ds = ingest.ingest_log(ROOT / "data" / "flight-01.mcap")
    back = Dataset.load(tmp_path / "ds")
    for name in ("t", "position", "quaternion", "reference", "velocity", "valid", "interpolated", "outlier"):
        a, b = getattr(ds, name), getattr(back, name)
        np.testing.assert_array_equal(np.asarray(a, dtype=np.asarray(b).dtype), b)
    assert back.segments == ds.segments
