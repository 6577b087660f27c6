"""Faults end to end: whole episodes (short starts near the aligned pose, 320 x 240 camera) with
one recoverable fault (an occluded fiducial: three suffice, the robot docks) and one
unrecoverable one (a stuck-on thruster: detected, cancelled, braked, ABORT at rest)."""

import numpy as np
import pytest

from drake_dock.config.scenario import load_scenario
from drake_dock.control.supervisor_logic import Phase
from drake_dock.evaluation.episode import prepare_scenario, run_episode

pytestmark = pytest.mark.slow

NEAR = """
camera: {width: 320, height: 240, fx: 250.0, fy: 250.0, cx: 160.0, cy: 120.0, rate_hz: 15.0}
perception: {preprocess: {pixel_stride: 2}}
robot_initial_pose: {x: 1.45, y: 0.03, yaw_deg: 2.0}
max_duration_s: 40.0
"""


def _episode(faults: str):
    scenario, _ = prepare_scenario(load_scenario(data=NEAR + faults))
    return run_episode(scenario, plots=False)


def test_an_occluded_fiducial_during_dock_still_docks():
    result = _episode(
        "faults: [{kind: occlude_fiducial, index: 1, start_s: [4.0], duration_s: [2.5]}]"
    )
    metrics, log = result.metrics, result.log
    window = (log.times > 4.2) & (log.times < 6.4) & (log.phase == Phase.DOCK)
    assert np.any(window)
    assert np.all(log.features_valid[window, 1] == 0)  # the fault was on ...
    assert np.all(log.features_valid[window][:, [0, 2, 3]] == 1)  # ... and three suffice
    assert metrics["outcome"] in ("docked", "docked_after_retry"), metrics["abort_reason"]
    assert not metrics["unsafe"], metrics["unsafe_reasons"]


def test_a_stuck_on_thruster_ends_in_a_safe_abort():
    result = _episode(
        "faults: [{kind: thruster_failure, index: 2, mode: stuck_on, start_s: [4.0]}]"
    )
    metrics, log = result.metrics, result.log
    assert metrics["outcome"] == "safe_abort", (metrics["abort_reason"], metrics["unsafe_reasons"])
    assert metrics["abort_reason"] == "thruster_failure"
    mode, index, _, when, _ = metrics["thruster_fault"].split()
    assert (mode, index) == ("stuck_on", "2") and 4.0 < float(when) < 5.6
    assert metrics["final_speed_m_s"] < 0.02
    # Through the brake and the abort the stuck thruster's opposite stays open: pair 1 at -1.
    after = log.times > float(when) + 0.2
    np.testing.assert_allclose(log.thrust[after, 1], -1.0)


def test_a_stuck_off_thruster_is_flown_around_and_the_robot_docks():
    result = _episode(
        "faults: [{kind: thruster_failure, index: 1, mode: stuck_off, start_s: [3.0]}]"
    )
    metrics, log = result.metrics, result.log
    mode, index, _, when, _ = metrics["thruster_fault"].split()
    # Declared within 2.6 s: the window (0.8 s), the persistence (0.3 s), and the windows in which
    # the commanded thruster was fully open ("dead" and "its opposite stuck open" look alike).
    assert (mode, index) == ("stuck_off", "1") and 3.0 < float(when) < 5.6
    assert metrics["outcome"] == "docked", metrics["abort_reason"]
    # Pair 0 pushes one way only after the detection (its "-" thruster is dead).
    assert np.all(log.thrust[log.times > float(when) + 0.2, 0] >= 0.0)


def test_odometry_lost_for_good_brakes_blind_and_ends_at_rest():
    result = _episode("faults: [{kind: odometry_dropout, start_s: [6.0], duration_s: [100.0]}]")
    metrics, log = result.metrics, result.log
    assert metrics["abort_reason"] == "stale_data"
    assert metrics["outcome"] == "safe_abort", metrics["unsafe_reasons"]
    aborted = log.times[np.nonzero(log.phase == Phase.ABORT)[0][0]]
    speed_at_abort = np.hypot(*log.robot_state[log.times >= aborted][0, 3:5])
    assert speed_at_abort > 0.02  # moving when the odometry went: coasting would be unsafe
    assert metrics["final_speed_m_s"] < 0.02
    thrusting = np.any(np.abs(log.thrust) > 1e-6, axis=1) & (log.times >= aborted)
    assert np.any(thrusting)
    assert log.times[thrusting].max() <= aborted + 2.0 + 1e-6  # recovery.blind_brake_max_s


@pytest.mark.parametrize("guard", [True, False])
def test_a_wrong_estimate_that_passes_every_check_is_stopped_by_the_guard(guard):
    # The estimate puts the station 1.2 m deeper than it is: the aligned pose it gives lies
    # inside the real station, and ALIGN flies there at full speed.
    settings = "" if guard else "control: {supervisor: {proximity_brake_accel_m_s2: 0.0}}\n"
    settings += "" if guard else "max_duration_s: 20.0\n"  # the contact comes at ~10 s
    result = _episode(
        settings
        + "recovery: {max_attempts: 1}\n"
        + "faults: [{kind: estimate_offset, dx_m: [-1.2], start_s: [0.0]}]"
    )
    metrics = result.metrics
    if not guard:  # the danger is real: without the guard the robot hits the station
        assert metrics["outcome"] == "unsafe" and metrics["first_contact_s"] is not None
        return
    assert metrics["abort_reason"] == "station_proximity", metrics["abort_reason"]
    assert metrics["outcome"] == "safe_abort", metrics["unsafe_reasons"]
    assert metrics["first_contact_s"] is None and metrics["missed_contacts"] == 0
    assert metrics["final_speed_m_s"] < 0.02
