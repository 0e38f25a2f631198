"""Frozen-frame detection benchmark: recall on injected freezes, false positives on its two traps.

    .venv/bin/python -m benchmarks.bench_freeze [--seeds 30] [--duration 120]

Streams are 100 Hz mocap positions made here from explicit seeds (no simulator
physics: the detector sees positions only):

* ``flight``: a smooth random trajectory (three sinusoids per axis, speeds up to
  about 1 m/s) with white noise, written as float64, as Motive's 6-decimal export
  (1 um) or at 0.1 mm resolution.  Freezes of 3 to 30 frames are injected (each
  repeats the frame before it bit for bit; the true motion resumes after it, a
  jump) and :func:`sysid.data.quality.find_frozen` must find them.
* ``rest``: a drone sitting still on the ground, 0.1 mm resolution, noise from
  0.01 to 0.3 mm; ``hover``: a slow hover wander of 1 to 20 mm at 0.1 mm
  resolution and 0.02 to 1 mm noise; ``noise-1mm``: the flight stream with 1 mm
  noise and no freeze.  Nothing is frozen there: every flagged frame is a false
  positive.

Results go to ``benchmarks/results/freeze.json``: recall per freeze length (frames
found / frames injected, and whole runs found), and false-positive frames and runs
per configuration, with their rate per hour of mocap.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RATE_HZ = 100.0
LENGTHS = tuple(range(3, 31))
FLIGHT_CONFIGS = (  # name, noise std [m], resolution [m] (0: float64)
    ("noise-1mm-float", 1e-3, 0.0),
    ("noise-1mm-6dec", 1e-3, 1e-6),
    ("noise-1mm-0.1mm", 1e-3, 1e-4),
    ("noise-0.3mm-0.1mm", 3e-4, 1e-4),
)
REST_NOISE = (1e-5, 3e-5, 1e-4, 3e-4)
HOVER = ((1e-3, 2e-5), (5e-3, 2e-5), (5e-3, 5e-5), (2e-2, 1e-4), (5e-3, 3e-4), (2e-2, 1e-3))  # (wander amplitude, noise) [m]


def _times(n: int) -> np.ndarray:
    return np.rint(np.arange(n) * (1e9 / RATE_HZ)).astype(np.int64)


def _quantise(p: np.ndarray, resolution: float) -> np.ndarray:
    return p if resolution == 0 else np.round(p / resolution) * resolution


def flight_stream(rng: np.random.Generator, n: int, noise: float, resolution: float) -> np.ndarray:
    """Positions (n, 3) [m] of a smooth random flight (speeds up to about 1 m/s) with noise."""
    s = np.arange(n) / RATE_HZ
    f = rng.uniform(0.05, 0.25, (3, 3))
    amp = rng.uniform(0.2, 0.5, (3, 3))
    ph = rng.uniform(0, 2 * np.pi, (3, 3))
    path = np.stack([(amp[a][:, None] * np.sin(2 * np.pi * f[a][:, None] * s + ph[a][:, None])).sum(0) for a in range(3)], 1)
    return _quantise(path + [0.0, 0.0, -1.2] + rng.normal(0.0, noise, (n, 3)), resolution)


def rest_stream(rng: np.random.Generator, n: int, noise: float, resolution: float = 1e-4) -> np.ndarray:
    """A body at rest on the ground (positions (n, 3) [m]) at ``resolution``."""
    base = np.array([0.4, -0.3, -0.02]) + rng.uniform(-resolution, resolution, 3)
    return _quantise(base + rng.normal(0.0, noise, (n, 3)), resolution)


def hover_stream(rng: np.random.Generator, n: int, amplitude: float, noise: float, resolution: float = 1e-4) -> np.ndarray:
    """A hovering drone: slow wander of ``amplitude`` [m] plus noise, at ``resolution``."""
    s = np.arange(n) / RATE_HZ
    f = rng.uniform(0.05, 0.5, (3, 4))
    ph = rng.uniform(0, 2 * np.pi, (3, 4))
    wander = amplitude * np.stack([np.sin(2 * np.pi * f[a][:, None] * s + ph[a][:, None]).sum(0) / 2 for a in range(3)], 1)
    return _quantise(np.array([0.0, 0.0, -1.0]) + wander + rng.normal(0.0, noise, (n, 3)), resolution)


def inject(rng: np.random.Generator, p: np.ndarray, lengths, spacing: int) -> tuple[np.ndarray, np.ndarray, list]:
    """Freeze runs of ``lengths`` frames, at least ``spacing`` frames apart; returns (p, mask, runs)."""
    p = p.copy()
    mask = np.zeros(p.shape[0], dtype=bool)
    runs = []
    at = spacing
    for length in lengths:
        k = at + int(rng.integers(0, spacing // 2))
        if k + length + 1 >= p.shape[0]:
            break
        p[k + 1 : k + 1 + length] = p[k]
        mask[k + 1 : k + 1 + length] = True
        runs.append((k + 1, length))
        at = k + length + spacing
    return p, mask, runs


def _detect(p: np.ndarray) -> np.ndarray:
    from sysid.data.quality import find_frozen

    frozen, _, _ = find_frozen(_times(p.shape[0]), p, np.ones(p.shape[0], dtype=bool))
    return frozen


def _false(frozen: np.ndarray) -> tuple[int, int]:
    from sysid.data.segmentation import runs

    return int(frozen.sum()), len(runs(frozen))


def run(seeds: int, duration: float) -> dict:
    n = int(round(duration * RATE_HZ))
    recall = []
    for name, noise, resolution in FLIGHT_CONFIGS:
        found = {L: [0, 0, 0, 0] for L in LENGTHS}  # frames found, frames injected, runs found, runs injected
        false_frames = 0
        for seed in range(seeds):
            rng = np.random.default_rng([seed, 1])
            lengths = list(rng.permutation(LENGTHS))
            p, mask, runs = inject(rng, flight_stream(rng, n, noise, resolution), lengths, spacing=150)
            frozen = _detect(p)
            false_frames += int((frozen & ~mask).sum())
            for k, L in runs:
                hit = int(frozen[k : k + L].sum())
                f = found[L]
                f[0] += hit
                f[1] += L
                f[2] += int(hit == L)
                f[3] += 1
        frames_found = sum(v[0] for v in found.values())
        frames_injected = sum(v[1] for v in found.values())
        recall.append({
            "stream": name, "noise_m": noise, "resolution_m": resolution,
            "recall_frames": frames_found / frames_injected,
            "recall_runs": sum(v[2] for v in found.values()) / sum(v[3] for v in found.values()),
            "by_length": {str(L): {"recall_frames": v[0] / v[1] if v[1] else None, "runs": v[3], "runs_found": v[2]}
                          for L, v in found.items()},
            "false_positive_frames": false_frames,
        })  # fmt: skip
    fp = []
    cases = [("noise-1mm", {"noise": 1e-3, "resolution": 0.0}, lambda r: flight_stream(r, n, 1e-3, 0.0))]
    cases += [("noise-1mm-6dec", {"noise": 1e-3, "resolution": 1e-6}, lambda r: flight_stream(r, n, 1e-3, 1e-6))]
    cases += [(f"rest-{s * 1e3:g}mm", {"noise": s, "resolution": 1e-4}, lambda r, s=s: rest_stream(r, n, s)) for s in REST_NOISE]
    cases += [(f"hover-{a * 1e3:g}mm-{s * 1e3:g}mm", {"wander": a, "noise": s, "resolution": 1e-4},
               lambda r, a=a, s=s: hover_stream(r, n, a, s)) for a, s in HOVER]  # fmt: skip
    for name, params, make in cases:
        frames = runs = 0
        for seed in range(seeds):
            f, r = _false(_detect(make(np.random.default_rng([seed, 2]))))
            frames += f
            runs += r
        hours = seeds * duration / 3600
        fp.append({"stream": name, **params, "false_frames": frames, "false_runs": runs,
                   "false_runs_per_hour": runs / hours, "frames_examined": seeds * n})  # fmt: skip
    return {"recall": recall, "false_positives": fp}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=30, help="streams per configuration (30)")
    parser.add_argument("--duration", type=float, default=120.0, help="length of each stream [s] (120)")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "freeze.json"))
    args = parser.parse_args(argv)
    from sysid import __version__
    from sysid.atomic import write_json

    t = time.perf_counter()
    results = run(args.seeds, args.duration)
    seconds = time.perf_counter() - t
    doc = {
        "benchmark": "frozen-frame detection (sysid.data.quality.find_frozen, default alpha, window and max_s)",
        "sysid_version": __version__,
        "rate_hz": RATE_HZ,
        "seeds": args.seeds,
        "duration_s": args.duration,
        "freeze_lengths_frames": [LENGTHS[0], LENGTHS[-1]],
        "seconds": seconds,
        **results,
    }
    write_json(args.out, doc)
    print(f"recall on injected freezes of {LENGTHS[0]}-{LENGTHS[-1]} frames ({args.seeds} x {args.duration:g} s per stream):")
    for r in results["recall"]:
        short = r["by_length"]["3"]["recall_frames"]
        print(f"  {r['stream']:<20} frames {r['recall_frames']:.4f}  runs {r['recall_runs']:.4f}  "
              f"(3-frame runs {short:.3f})  false frames {r['false_positive_frames']}")  # fmt: skip
    print("false positives on streams without freezes:")
    for r in results["false_positives"]:
        print(f"  {r['stream']:<20} frames {r['false_frames']:<5} runs {r['false_runs']:<3} ({r['false_runs_per_hour']:.2f}/h)")
    print(f"wrote {args.out} ({seconds:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
