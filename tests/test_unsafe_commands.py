"""The unsafe commands of an episode's log: non-finite, outside [-1, 1], thrust on stale odometry
(any phase) or on a stale camera (the phases flown on it), after the supervisor's grace."""

import numpy as np

from drake_dock.control.supervisor_logic import Phase
from drake_dock.evaluation.metrics import EpisodeLog, command_violations

T = np.arange(0.0, 3.0, 0.05)


def _log(thrust, data_age, phase=Phase.DOCK):
    n = len(T)
    return EpisodeLog(
        times=T,
        robot_state=np.zeros((n, 6)),
        phase=np.full(n, int(phase)),
        features_px=np.zeros((n, 8)),
        features_valid=np.ones((n, 4)),
        pose_estimate=np.zeros((n, 4)),
        weights=np.zeros((n, 2)),
        lyapunov=np.zeros((n, 4)),
        thrust=np.asarray(thrust, dtype=float),
        data_age=np.asarray(data_age, dtype=float),
    )


def test_a_clean_log_has_no_violation():
    thrust = np.full((len(T), 4), 0.3)
    assert command_violations(_log(thrust, np.full((len(T), 2), 0.05)), 0.5) == []


def test_non_finite_and_out_of_range_commands_are_unsafe():
    thrust = np.full((len(T), 4), 0.3)
    thrust[10, 2] = np.nan
    thrust[20, 0] = 1.2
    reasons = command_violations(_log(thrust, np.full((len(T), 2), 0.05)), 0.5)
    assert reasons == [
        "non-finite thrust command at 0.50 s",
        "thrust command outside [-1, 1] at 1.00 s",
    ]


def test_thrust_on_stale_data_is_unsafe_after_the_grace():
    thrust = np.full((len(T), 4), 0.3)
    age = np.full((len(T), 2), 0.05)
    age[:, 0] = np.maximum(T - 1.0, 0.02)  # odometry stops at 1 s: 0.75 s old at 1.75 s
    reasons = command_violations(_log(thrust, age), 0.5)
    assert reasons == ["thrust on stale odometry at 1.80 s"]
    # Zero thrust on stale data is what the supervisor should do: safe.
    thrust[T > 1.5] = 0.0
    assert command_violations(_log(thrust, age), 0.5) == []


def test_a_stale_camera_matters_only_in_the_phases_flown_on_it():
    thrust = np.full((len(T), 4), 0.3)
    age = np.full((len(T), 2), 0.05)
    age[:, 1] = 2.0
    assert command_violations(_log(thrust, age, Phase.DOCK), 0.5) == [
        "thrust on a stale camera at 0.00 s"
    ]
    assert command_violations(_log(thrust, age, Phase.BRAKE), 0.5) == []


def test_the_hull_through_a_lab_wall_is_unsafe():
    """The lab's walls are drawn only (the plant lets the robot through): envelope seed 53 flew
    through the side wall (y = 2.5 m) after a far wall cluster was taken for the station."""
    from drake_dock.evaluation.metrics import judged_outcome, lab_wall_hit
    from drake_dock.station.docking import DockingJudge

    n = len(T)
    log = _log(np.zeros((n, 4)), np.full((n, 2), 0.05))
    log.robot_state[:, 0] = 2.0
    log.robot_state[:, 1] = np.linspace(2.0, 2.5, n)  # towards the side wall at 2.5 m
    hit = lab_wall_hit(log, 0.15)
    first = int(np.argmax(log.robot_state[:, 1] > 2.5 - 0.15))
    assert hit == (
        f"hull at the lab's side wall at (2.00, {log.robot_state[first, 1]:.2f}) m, "
        f"t = {T[first]:.1f} s"
    )
    assert lab_wall_hit(log, 0.0) is None  # the centre never passes the wall's face
    log.robot_state[:, 1] = 0.0
    log.robot_state[:, 0] = np.linspace(-0.5, -1.2, n)  # backwards into the back wall
    assert "back wall" in lab_wall_hit(log, 0.15)

    def outcome_of_an_abort():
        return judged_outcome(
            DockingJudge((0.0, 0.0, 0.0)),
            success=False,
            attempts=1,
            aborted=True,
            final_x6=np.zeros(6),
            log=log,
            hull_radius_m=0.15,
        )

    outcome = outcome_of_an_abort()
    assert outcome["outcome"] == "unsafe" and "back wall" in outcome["unsafe_reasons"][0]
    log.robot_state[:, 0] = 1.0  # inside, clear of every wall: a safe abort
    assert outcome_of_an_abort()["outcome"] == "safe_abort"
