"""Stage benchmarks of the control package for ``drake-dock bench`` (stages ``mpvs`` and
``scheduler``): ``function(scenario, repeats) -> drake_dock.evaluation.timing.StageTiming``."""

from __future__ import annotations

import time

import numpy as np

from drake_dock.control.feature_dynamics import fiducials_W, project_points_px
from drake_dock.control.lyapunov_weights import HybridScheduler
from drake_dock.control.mpvs_policy import MpvsPolicy
from drake_dock.control.synthetic_loop import run_synthetic_docking
from drake_dock.evaluation.timing import StageTiming


def bench_mpvs(scenario, repeats: int = 30):
    """ms per warm-started closed-loop MPVS tick over whole synthetic dockings from the
    scenario's start (at least ``repeats`` ticks, every tick of each docking: the first ticks,
    far from the station with the limits active, are the hardest, and a cut after ``repeats``
    ticks measured only those)."""

    K = scenario.camera.intrinsics()
    cfg = scenario.control
    policy = MpvsPolicy(cfg, scenario.vehicle, K)
    p, s = scenario.robot_initial_pose, scenario.station_pose
    samples: list[float] = []
    while len(samples) < repeats:
        result = run_synthetic_docking(
            scenario.weighting.mode,
            start=p.xy_yaw(),
            station=s.xy_yaw(),
            control=cfg,
            weighting=scenario.weighting,
            vehicle=scenario.vehicle,
            K=K,
            policy=policy,
            max_time_s=min(scenario.max_duration_s, 60.0),
        )
        policy.reset()
        samples.extend(result.solve_ms.tolist())
        if result.solve_ms.size == 0:
            break
    return StageTiming(samples)


def bench_scheduler(scenario, repeats: int = 30):
    """ms per HybridScheduler step (Lyapunov rates (5.12)-(5.14) and the weights)."""

    K = scenario.camera.intrinsics()
    scheduler = HybridScheduler(scenario.weighting, K)
    rng = np.random.default_rng(0)
    station = np.zeros(3)
    samples = []
    for _ in range(repeats + 2):
        x6 = np.array(
            [rng.uniform(0.6, 1.8), rng.uniform(-0.2, 0.2), rng.uniform(-0.1, 0.1), -0.05, 0.0, 0.0]
        )
        s, Z = project_points_px(fiducials_W(station), x6, K)
        start = time.perf_counter()
        scheduler.step(x6, np.array([0.458, 0, 0, 0, 0, 0]), s.reshape(-1), Z, x6[3:6], True)
        samples.append(1e3 * (time.perf_counter() - start))
    return StageTiming(samples[2:])


STAGE_BENCHMARKS = [("scheduler", bench_scheduler), ("mpvs", bench_mpvs)]
