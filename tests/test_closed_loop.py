"""The whole simulated diagram docks, judged from ground truth (a short, low-resolution episode)."""

import json

import numpy as np
import pytest

from drake_dock.cli import main
from drake_dock.docking_judge import docking_errors
from drake_dock.metrics import METRIC_KEYS
from drake_dock.station_geometry import docked_robot_pose_W

# 320 x 240 camera (intrinsics scaled with it), dense back-projection to make up for it, a start
# 1.5 m from the station, the default noise.
LOW_RES = """
seed: 3
camera: {width: 320, height: 240, fx: 250.0, fy: 250.0, cx: 160.0, cy: 120.0, rate_hz: 15.0}
perception: {preprocess: {pixel_stride: 2}}
robot_initial_pose: {x: 1.5, y: 0.08, yaw_deg: 4.0}
max_duration_s: 45.0
"""


@pytest.fixture(scope="module")
def docked_episode(tmp_path_factory):
    out = tmp_path_factory.mktemp("dock")
    scenario = out / "low.yaml"
    scenario.write_text(LOW_RES)
    code = main(["dock", "--scenario", str(scenario), "--out", str(out / "run")])
    return code, out / "run"


def test_episode_docks_by_ground_truth(docked_episode):
    code, out = docked_episode
    metrics = json.loads((out / "metrics.json").read_text())
    assert code == 0, metrics.get("abort_reason")
    assert metrics["success"] is True and metrics["abort_reason"] is None
    # The final true pose is mated (the judge's criteria, re-checked here from the numbers).
    assert abs(metrics["final_lateral_m"]) <= 0.01
    assert abs(metrics["final_yaw_deg"]) <= 2.0
    assert metrics["final_gap_m"] <= 0.005
    assert metrics["contact_closing_speed_m_s"] <= 0.05
    # GO-ICP + GICP found the station: estimate within 2 cm / 1 deg of the truth.
    assert metrics["pose_error_position_m"] < 0.02
    assert metrics["pose_error_attitude_deg"] < 1.0
    assert metrics["sse_features_px"] < 10.0


def _worker_children() -> list[int]:
    """PIDs of this process's children that run drake_dock.worker_process."""
    import os
    from pathlib import Path

    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            ppid = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (proc / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == os.getpid() and b"drake_dock.worker_process" in cmdline:
            found.append(int(proc.name))
    return found


def test_the_episode_stops_its_worker_processes(docked_episode):
    import time

    deadline = time.monotonic() + 10.0
    while _worker_children() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _worker_children() == []


def test_metrics_file_has_every_contract_key_and_outputs_exist(docked_episode):
    _, out = docked_episode
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(METRIC_KEYS) <= set(metrics)
    assert metrics["docking_duration_s"] > metrics["hybrid_duration_s"] > 0
    for name in (
        "replay.html",
        "feature_error.png",
        "feature_motion.png",
        "weights_lyapunov.png",
        "path_thrust.png",
    ):
        assert (out / name).stat().st_size > 1000, name


def test_docking_errors_of_the_docked_pose_reference():
    """The reference the metrics use: the docked pose is mated with zero errors."""
    station = (0.3, -0.2, np.deg2rad(25.0))
    x6 = np.concatenate([docked_robot_pose_W(station), np.zeros(3)])
    errors = docking_errors(x6, station)
    assert errors.mated and abs(errors.gap_m) < 1e-12
