"""GICP tracking on the scenario's depth frames: error and CPU time of GICP settings.

For each range (the robot 1.2, 2.1 and 3.0 m in front of the station, off its axis and turned a
little) the station is rendered once with the episode world's true camera and built station, and
each seed draws ``--updates`` fresh depth frames from the scenario's depth model (stereo in
diagrams/sim.yaml), preprocessed as in the loop. Each variant (GICP settings over the scenario's)
tracks every sequence as the tracker does: the first refinement from a start 6 mm off, then
tracking updates from the last result, blended with the tracker's smoothing. Printed per range
and variant: the median filtered position error of each sequence (after its first 5 updates),
the worst one, the median attitude error per sequence, and the median and mean CPU time of a
tracking update (``time.process_time``: less sensitive to a busy machine than wall time, not
immune; the mean includes the updates that build a visible model). A variant may change the
model (``model_spacing_m``, ``covariance_neighbours``).

    python scripts/measure_gicp_tracking.py
    python scripts/measure_gicp_tracking.py \
        --variants '{"now": {}, "it20": {"tracking_max_iterations": 20}}'
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from drake_dock.config.scenario import ScenarioError, load_scenario
from drake_dock.evaluation.pose_experiment import (
    PosePipeline,
    WorldCamera,
    pose_errors,
    robot_pose_W,
)
from drake_dock.systems.gicp_tracker import blend_poses, smoothing_weight

# (range [m], offset across the axis [m], yaw [deg]) of the robot in the station frame.
VIEWS = ((1.2, 0.1, 5.0), (2.1, 0.35, 8.0), (3.0, -0.6, -12.0))
# The first refinement starts this far from the true station [m].
START_OFFSET_M = (0.005, -0.004, 0.0)


def track(pipe, clouds, X_WS_true, alpha):
    """(filtered errors (position, attitude) after the 5th update, CPU times of the tracking
    updates) of one sequence, with ``pipe``'s GICP settings."""
    X_WS = X_WS_true.copy()
    X_WS[:3, 3] += START_OFFSET_M
    errors, cpu = [], []
    for k, cloud in enumerate(clouds):
        start = time.process_time()
        X_new, _ = pipe.refine(cloud, X_WS, tracking=k > 0)
        if k > 0:
            cpu.append(time.process_time() - start)
        X_WS = blend_poses(X_WS, X_new, 1.0 if k == 0 else alpha)
        if k >= 5:
            errors.append(pose_errors(X_WS, X_WS_true))
    return np.array(errors), np.array(cpu)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="diagrams/sim.yaml")
    parser.add_argument("--variants", default='{"scenario": {}}', help="JSON: name -> GICP fields")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--updates", type=int, default=20)
    args = parser.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
        variants = json.loads(args.variants)
    except (ScenarioError, json.JSONDecodeError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    pipe, camera = PosePipeline(scenario), WorldCamera(scenario)
    fields = {f.name for f in dataclasses.fields(pipe.config.gicp)}
    for name, overrides in variants.items():
        unknown = sorted(set(overrides) - fields)
        if unknown:
            print(f"error: variant {name!r}: no GICP setting {', '.join(unknown)}", file=sys.stderr)
            return 2
    X_WS_true = scenario.station_pose.pose_W().GetAsMatrix4()
    alpha = smoothing_weight(
        pipe.config.tracking_period_s, pipe.config.gicp.smoothing_time_constant_s
    )
    scenario_config = pipe.config
    for distance, lateral, yaw in VIEWS:
        frame = camera.frame(robot_pose_W(scenario, distance, lateral, yaw))
        X_WO = frame.X_WO.GetAsMatrix4()
        sequences = []
        for seed in range(12, 12 + args.seeds):
            rng = np.random.default_rng(seed)
            depths = [camera.noisy_depth(frame, rng) for _ in range(args.updates)]
            sequences.append([pipe.preprocess(depth, X_WO) for depth in depths])
        for name, overrides in variants.items():
            gicp = dataclasses.replace(scenario_config.gicp, **overrides)
            pipe.config = dataclasses.replace(scenario_config, gicp=gicp)
            runs = [track(pipe, s, X_WS_true, alpha) for s in sequences]
            position = " ".join(f"{1e3 * np.median(e[:, 0]):5.1f}" for e, _ in runs)
            attitude = " ".join(f"{np.median(e[:, 1]):4.2f}" for e, _ in runs)
            worst = max(1e3 * e[:, 0].max() for e, _ in runs)
            cpu = 1e3 * np.concatenate([c for _, c in runs])
            print(
                f"{distance:.1f} m {name:12s} position {position} mm (worst {worst:5.1f}),"
                f" attitude {attitude} deg | CPU {np.median(cpu):5.1f} ms per tracking update"
                f" (mean {np.mean(cpu):5.1f})",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
