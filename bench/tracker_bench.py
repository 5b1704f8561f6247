"""Tracker benchmark: the update cost per teammate per frame, and the coast's consistency.

python -m bench.tracker_bench [--steps N] [--teammates K] [--window S] [--seeds N] [--json OUT]

Synthetic drives at 10 Hz: the ego and K teammates, each with the world's odometer
(nope.odometry.OdometryNoise: a wheel-scale error and a gyro bias drawn once per vehicle,
white distance and rate noise, the midpoint rule's error), and the matcher's fixes with
0.3 m and 1 deg of noise.

- **Speed.** A run of N frames: a fix in 70 % of the frames, 5 % of the packets lost and
  10 % one to three steps late. Timed per frame: the ego's odometry, every packet's
  `predict` (the gate's prior) and `receive`, and `frame`; the cost per teammate is the
  frame's total over K. Target: at most 1 ms. Reported per tenth of the run too, so that
  growth shows; `--window` sets the fixed lag (a huge one keeps every variable in iSAM2).
- **Coast.** `--seeds` drives of 8 s with fixes in every frame but a 3 s gap: how far the
  truth is from the track at the gap's end in its covariance (the normalized error, 2 on
  average for a position covariance that is right) and how often the truth stays inside
  the 3-sigma ellipse through the whole gap (and the same error while fixes come in), for
  three horizons over which the link noise spreads the odometers' constant errors
  (`bias_horizon_s`; 0.1 s: not spread).
- **Long coast.** The same drives, 9 s of fixes and then 20 s without: the position error
  at the end and its normalized error, with the drift (nope.tracking.drift: the
  odometers' constants, estimated from the track's fixes) and without.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from nope.odometry import Odometry, OdometryNoise, between, compose
from nope.tracking import Fix, Tracker, TrackerConfig

STEP_S = 0.1
NOISE = OdometryNoise()  # the world's odometer
FIX_COVARIANCE = np.diag([0.3**2, 0.3**2, np.radians(1.0) ** 2])


def drive(rng, steps: int, start: np.ndarray) -> np.ndarray:
    """True poses [steps x 3]: 8 to 12 m/s with a slowly changing turn rate."""
    speed, rate, poses = rng.uniform(8, 12), 0.0, [start]
    for _ in range(steps - 1):
        rate = 0.98 * rate + rng.normal(0, 0.01)
        poses.append(compose(poses[-1], np.array([speed * STEP_S, 0.0, rate * STEP_S])))
    return np.array(poses)


def odometer(rng, truth: np.ndarray, noise: OdometryNoise = NOISE) -> list[Odometry]:
    """The world's odometer on a drive (docs/world.md), from step 0; no covariance (the
    tracker takes increments' covariances from the noise model)."""
    scale = noise.wheel_scale_sigma * rng.standard_normal()
    bias = np.radians(noise.gyro_bias_sigma_deg_s) * rng.standard_normal()
    rate_sigma = np.radians(noise.gyro_noise_deg_s_per_sqrt_hz) * np.sqrt(STEP_S)
    pose, out = np.zeros(3), [Odometry(0, 0, np.zeros(3), np.zeros((3, 3)))]
    for t in range(1, len(truth)):
        motion = between(truth[t - 1], truth[t])
        distance = np.hypot(motion[0], motion[1])
        measured = distance * (1 + scale)
        measured += noise.wheel_noise_m_per_sqrt_m * np.sqrt(distance) * rng.standard_normal()
        gyro = bias * STEP_S + rate_sigma * rng.standard_normal()
        chord = np.arctan2(motion[1], motion[0]) + gyro / 2
        step = [measured * np.cos(chord), measured * np.sin(chord), motion[2] + gyro]
        pose = compose(pose, step)
        out.append(Odometry(0, t, pose, np.zeros((3, 3))))
    return out


def a_fix(rng, ego: np.ndarray, mate: np.ndarray) -> Fix:
    noisy = between(ego, mate) + rng.normal(0, np.sqrt(np.diag(FIX_COVARIANCE)))
    return Fix(noisy, FIX_COVARIANCE, num_inliers=5)


def speed(steps: int, teammates: int, window_s: float, seed: int = 0) -> np.ndarray:
    """Seconds per teammate of every frame [steps]."""
    rng = np.random.default_rng(seed)
    ego = drive(rng, steps, np.zeros(3))
    mates = [drive(rng, steps, np.array([rng.uniform(10, 40), rng.uniform(-8, 8), 0.0]))
             for _ in range(teammates)]  # fmt: skip
    ego_odometry = odometer(rng, ego)
    mate_odometry = [odometer(rng, m) for m in mates]
    arrivals: dict[int, list[tuple[int, int]]] = {}
    for k in range(teammates):
        for step in range(steps):
            if step > 0 and rng.random() < 0.05:
                continue  # lost
            late = rng.integers(1, 4) if step > 0 and rng.random() < 0.1 else 0
            arrivals.setdefault(min(step + late, steps - 1), []).append((k, step))
    tracker = Tracker(TrackerConfig(window_s=window_s))
    cost = np.zeros(steps)
    for step in range(steps):
        packets = arrivals.get(step, [])
        fixes = [
            a_fix(rng, ego[s], mates[k][s]) if rng.random() < 0.7 or s == 0 else None
            for k, s in packets
        ]
        began = time.perf_counter()
        tracker.ego_odometry(ego_odometry[step])
        for (k, s), fix in zip(packets, fixes):
            tracker.predict(k, s, mate_odometry[k][s])
            tracker.receive(k, s, mate_odometry[k][s], fix)
        tracker.frame(step)
        cost[step] = (time.perf_counter() - began) / teammates
    return cost


def speed_summary(cost: np.ndarray) -> dict:
    ms = cost * 1e3
    return {
        "mean_ms": round(float(ms.mean()), 4),
        "median_ms": round(float(np.median(ms)), 4),
        "p95_ms": round(float(np.percentile(ms, 95)), 4),
        "p99_ms": round(float(np.percentile(ms, 99)), 4),
        "max_ms": round(float(ms.max()), 4),
        "mean_ms_per_tenth": [round(float(t.mean()), 4) for t in np.array_split(ms, 10)],
    }


def coast(
    seeds: int,
    bias_horizon_s: float,
    gap=range(30, 60),
    steps: int = 80,
    estimate_drift: bool = True,
) -> dict:
    """The normalized position error at the end of a 3 s gap without fixes, the share of
    drives whose truth stays inside the 3-sigma ellipse through the gap, and the mean
    normalized error while fixes come in (after the first second)."""
    end_errors, inside, fixed, end_metres = [], [], [], []
    conf = TrackerConfig(bias_horizon_s=bias_horizon_s, estimate_drift=estimate_drift)
    for seed in range(seeds):
        rng = np.random.default_rng(1000 + seed)
        ego = drive(rng, steps, np.zeros(3))
        mate = drive(rng, steps, np.array([rng.uniform(10, 40), rng.uniform(-8, 8), 0.0]))
        ego_odometry, mate_odometry = odometer(rng, ego), odometer(rng, mate)
        tracker = Tracker(conf)
        sigmas = []
        for step in range(steps):
            tracker.ego_odometry(ego_odometry[step])
            fix = None if step in gap else a_fix(rng, ego[step], mate[step])
            tracker.receive("mate", step, mate_odometry[step], fix)
            (estimate,) = tracker.frame(step)
            error = estimate.pose[:2] - between(ego[step], mate[step])[:2]
            nees = float(error @ np.linalg.solve(estimate.covariance[:2, :2], error))
            if step in gap:
                sigmas.append(nees)
                metres = float(np.hypot(*error))
            elif step >= 10:
                fixed.append(nees)
        end_errors.append(sigmas[-1])
        end_metres.append(metres)
        inside.append(max(sigmas) < 9.0)
    return {
        "bias_horizon_s": bias_horizon_s,
        "estimate_drift": estimate_drift,
        "gap_s": len(gap) * STEP_S,
        "gap_end_nees_2d": round(float(np.mean(end_errors)), 3),
        "gap_end_error_m": {
            "mean": round(float(np.mean(end_metres)), 3),
            "median": round(float(np.median(end_metres)), 3),
            "p90": round(float(np.percentile(end_metres, 90)), 3),
        },
        "share_inside_3_sigma": round(float(np.mean(inside)), 3),
        "with_fixes_nees_2d": round(float(np.mean(fixed)), 3),
    }


def long_coast(seeds: int, estimate_drift: bool) -> dict:
    """9 s of fixes, then 20 s of odometry alone."""
    return coast(seeds, TrackerConfig().bias_horizon_s, range(90, 290), 290, estimate_drift)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=6000, help="frames (10 Hz): 6000 = 10 min")
    parser.add_argument("--teammates", type=int, default=4)
    parser.add_argument("--window", type=float, default=TrackerConfig().window_s, help="s")
    parser.add_argument("--seeds", type=int, default=40, help="drives of the coast (0: skip)")
    parser.add_argument("--json", help="write the result here")
    args = parser.parse_args(argv)
    result = {
        "speed": {
            "steps": args.steps,
            "teammates": args.teammates,
            "window_s": args.window,
            "per_teammate_per_frame": speed_summary(speed(args.steps, args.teammates, args.window)),
        },
        "coast": [coast(args.seeds, h) for h in (0.1, 1.0, 3.0)] if args.seeds else [],
        "coast_without_drift": [coast(args.seeds, 3.0, estimate_drift=False)] if args.seeds else [],
        "long_coast": [long_coast(args.seeds, on) for on in (True, False)] if args.seeds else [],
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print(json.dumps(result, indent=2))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
    return result


if __name__ == "__main__":
    main()
