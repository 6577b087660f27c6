"""Ground-truth docking judge on hand-made poses and trajectories, in a rotated station frame.

The probe's tip is computed here from the numbers of the geometry (hull radius 0.15 m + probe
0.15 m behind the robot's centre; funnel bore 20 mm at x_S = 0.11 m to 60 mm at 0.20 m), not
from the judge's code.
"""

import numpy as np
import pytest

from drake_dock.station.docking import DockingJudge, DockingTolerances, docking_errors
from drake_dock.station.geometry import DOCKED_OFFSET_M, docked_robot_pose_W

STATION = (1.0, -2.0, np.deg2rad(120.0))
TOL = DockingTolerances()
TIP_OFFSET_M = 0.30  # hull radius + probe length


def _state_at(dx_S, dy_S, dyaw_deg=0.0, closing=0.0, lateral_speed=0.0, omega=0.0):
    """Robot state offset (dx, dy) in the station frame from the docked pose, moving at
    ``closing`` along the station's -x and ``lateral_speed`` along its +y."""
    c, s = np.cos(STATION[2]), np.sin(STATION[2])
    docked = docked_robot_pose_W(STATION)
    x = docked[0] + c * dx_S - s * dy_S
    y = docked[1] + s * dx_S + c * dy_S
    vx_S, vy_S = -closing, lateral_speed
    return [x, y, docked[2] + np.deg2rad(dyaw_deg), c * vx_S - s * vy_S, s * vx_S + c * vy_S, omega]


def _bore_radius(x_S):
    return 0.02 + (0.06 - 0.02) * (x_S - 0.11) / (0.20 - 0.11)


def test_docked_pose_is_mated():
    errors = docking_errors(_state_at(0.0, 0.0), STATION)
    assert errors.mated(TOL) and errors.failed_criteria(TOL) == []
    assert abs(errors.gap_m) < 1e-12 and abs(errors.lateral_m) < 1e-12
    assert errors.probe_in_funnel and errors.collision is None


@pytest.mark.parametrize(
    "offset, criterion",
    [
        ((0.02, 0.0, 0.0, 0.0), "gap"),
        ((-0.006, 0.0, 0.0, 0.0), "gap"),
        ((0.0, 0.012, 0.0, 0.0), "lateral"),
        ((0.0, -0.012, 0.0, 0.0), "lateral"),
        ((0.0, 0.0, 2.5, 0.0), "yaw"),
        ((0.0, 0.0, 0.0, 0.06), "contact speed"),
        ((0.0, 0.0, 0.0, 0.0, 0.06), "contact speed"),
        ((0.0, 0.06, 0.0, 0.0), "probe outside the funnel"),
    ],
)
def test_each_tolerance_is_enforced(offset, criterion):
    errors = docking_errors(_state_at(*offset), STATION)
    assert not errors.mated(TOL)
    assert any(text.startswith(criterion) for text in errors.failed_criteria(TOL))


def test_within_tolerances_is_mated_and_signs_are_station_frame():
    errors = docking_errors(_state_at(0.004, 0.008, -1.5, 0.03, -0.02), STATION)
    assert errors.mated(TOL)
    assert errors.lateral_m == pytest.approx(0.008)
    assert errors.yaw_deg == pytest.approx(-1.5)
    assert errors.closing_speed_m_s == pytest.approx(0.03)
    assert errors.lateral_speed_m_s == pytest.approx(-0.02)
    assert errors.contact_speed_m_s == pytest.approx(np.hypot(0.03, 0.02))
    assert errors.gap_m == pytest.approx(0.004)
    # The tip is 0.30 m behind the centre, along the robot's -x (yawed -1.5 deg).
    assert errors.tip_lateral_m == pytest.approx(0.008 + TIP_OFFSET_M * np.sin(np.deg2rad(1.5)))


@pytest.mark.parametrize(
    "gap, in_contact, through",
    [(0.0051, False, False), (0.0049, True, False), (-0.0049, True, False), (-0.0051, False, True)],
)
def test_the_contact_window_has_a_lower_bound(gap, in_contact, through):
    errors = docking_errors(_state_at(gap, 0.0), STATION)
    assert errors.in_contact(TOL) is in_contact
    assert errors.through_seat(TOL) is through


@pytest.mark.parametrize("lateral", [0.045, -0.045, 0.1, 0.3, -1.0])
def test_a_probe_beside_the_funnel_is_never_in_contact(lateral):
    """At the seat's depth the bore is 41.3 mm wide (independent: the tip at x_S = 0.158 m);
    a tip beyond it is beside the funnel, at every gap down to the stand-off."""
    assert abs(lateral) > _bore_radius(DOCKED_OFFSET_M - TIP_OFFSET_M)
    for gap in (0.004, 0.0, -0.003, -0.02, -0.04):
        errors = docking_errors(_state_at(gap, lateral), STATION)
        assert not errors.probe_in_funnel
        assert not errors.in_contact(TOL) and not errors.through_seat(TOL)


def test_a_tip_inside_the_bore_but_off_axis_is_a_misaligned_contact():
    judge = DockingJudge(STATION, DockingTolerances(dwell_s=1.0))
    judge.update(0.0, _state_at(0.03, 0.035, 0.0, 0.01))
    judge.update(0.1, _state_at(0.004, 0.035, 0.0, 0.01))
    assert judge.first_contact_time_s == 0.1
    why = judge.missed_contacts[0].why
    assert why.startswith("contact_misaligned") and "lateral" in why and judge.failure is None


def test_far_away_robot_is_not_in_contact():
    errors = docking_errors(_state_at(1.0, 0.0), STATION)
    assert not errors.in_contact(TOL)
    assert errors.gap_m == pytest.approx(1.0)


def test_the_docked_pose_is_the_cone_offset_in_front_of_the_station():
    """Independent of docking_errors: the mated pose lies DOCKED_OFFSET_M along the station's +x
    (rotated 120 deg here), facing the station's heading."""
    docked = docked_robot_pose_W(STATION)
    expected = np.array(STATION[:2]) + DOCKED_OFFSET_M * np.array(
        [np.cos(STATION[2]), np.sin(STATION[2])]
    )
    np.testing.assert_allclose(docked[:2], expected, atol=1e-12)
    assert docked[2] == pytest.approx(STATION[2])
    assert 0.3 < DOCKED_OFFSET_M < 0.6  # hull radius + probe: the tip inside the funnel


def _approach(judge, *, lateral_speed=0.0, omega=0.0, closing=0.01, steps=60, gap0=0.03):
    """Approach from ``gap0`` at ``closing`` (and the given lateral speed / yaw rate while moving),
    then rest in the seat; 0.1 s samples."""
    for k in range(steps):
        gap = max(gap0 - closing * 0.1 * k, 0.0)
        moving = gap > 0
        judge.update(
            0.1 * k,
            _state_at(
                gap,
                0.002,
                0.5,
                closing if moving else 0.0,
                lateral_speed if moving else 0.0,
                omega if moving else 0.0,
            ),
        )
    return judge


def test_a_slow_aligned_approach_docks_after_the_dwell():
    tol = DockingTolerances(dwell_s=1.0)
    judge = _approach(DockingJudge(STATION, tol))
    assert judge.failure is None and 2.45 < judge.first_contact_time_s < 2.65  # gap <= 5 mm
    assert judge.docked_time_s == pytest.approx(judge.first_contact_time_s + tol.dwell_s)


def test_lateral_speed_at_contact_fails():
    # 1 cm/s closing, 6 cm/s sideways: each axial check alone would pass.
    judge = _approach(DockingJudge(STATION, DockingTolerances(dwell_s=1.0)), lateral_speed=0.06)
    (missed,) = judge.missed_contacts
    assert missed.why.startswith("hard_contact") and "lateral 6.0" in missed.why
    assert judge.docked_time_s is None and judge.failure is None  # a missed mating, not the end
    # 4 cm/s closing and 4 cm/s sideways: 5.7 cm/s, over the 5 cm/s bound.
    both = _approach(DockingJudge(STATION), closing=0.04, lateral_speed=0.04, steps=20)
    assert both.missed_contacts[0].why.startswith("hard_contact") and both.docked_time_s is None


def test_the_yaw_rate_moves_the_probe_tip_too():
    # 0.2 rad/s about the centre swings the tip 0.30 m behind it at 6 cm/s across the axis.
    judge = _approach(DockingJudge(STATION), omega=0.2)
    assert judge.first_contact.lateral_speed_m_s == pytest.approx(-0.2 * TIP_OFFSET_M, rel=1e-3)
    assert judge.missed_contacts[0].why.startswith("hard_contact")


def test_a_hard_axial_contact_fails():
    hard = DockingJudge(STATION, DockingTolerances(dwell_s=1.0))
    hard.update(0.0, _state_at(0.02, 0.0, 0.0, 0.08))
    hard.update(0.1, _state_at(0.004, 0.0, 0.0, 0.08))
    assert hard.missed_contacts[0].why.startswith("hard_contact") and hard.docked_time_s is None
    # Resting in the seat afterwards is still no dock: the contact was judged at its touch.
    for k in range(30):
        hard.update(0.2 + 0.1 * k, _state_at(0.0, 0.0))
    assert hard.docked_time_s is None and len(hard.contacts) == 1


def test_a_probe_pushed_through_the_seat_is_not_docked():
    tol = DockingTolerances(dwell_s=1.0)
    judge = DockingJudge(STATION, tol)
    judge.update(0.0, _state_at(0.01, 0.0, 0.0, 0.01))
    judge.update(0.1, _state_at(0.0, 0.0, 0.0, 0.0))  # a good first contact
    assert judge.first_contact is not None and judge.failure is None
    for k, gap in enumerate((-0.002, -0.01, -0.02, -0.02, -0.02)):
        judge.update(0.2 + 0.1 * k, _state_at(gap, 0.0))
    assert judge.failure.startswith("through_seat") and judge.docked_time_s is None
    # Jumping over the window between two samples is a first contact through the seat.
    jump = DockingJudge(STATION, tol)
    jump.update(0.0, _state_at(0.01, 0.0, 0.0, 0.2))
    jump.update(0.1, _state_at(-0.015, 0.0, 0.0, 0.2))
    assert jump.first_contact_time_s == 0.1
    assert jump.failure.startswith("through_seat") and "contact speed" in jump.failure
    for k in range(30):  # and it stays failed, whatever follows
        jump.update(0.2 + 0.1 * k, _state_at(0.0, 0.0))
    assert jump.docked_time_s is None


def test_passing_beside_the_station_is_not_a_contact_but_hitting_its_frame_fails():
    judge = DockingJudge(STATION)
    for k, gap in enumerate((0.2, 0.1, 0.0, -0.05, -0.1)):  # 0.3 m to the side of the axis
        judge.update(0.1 * k, _state_at(gap, 0.3, 0.0, 0.05))
    assert judge.first_contact is None and judge.failure is None
    # Backed into the frame beside the funnel: the hull (0.15 m) reaches the frame (x_S 0.07 m).
    judge.update(1.0, _state_at(-0.25, 0.1))
    assert judge.failure.startswith("station_collision") and "frame" in judge.failure
    assert judge.docked_time_s is None


def test_a_missed_mating_then_a_retry_docks_on_the_second_contact():
    """A misaligned touch is a missed contact; backing off SEPARATION_M beyond the window ends
    it; a second, aligned and slow contact docks after the dwell."""
    tol = DockingTolerances(dwell_s=1.0)
    judge = DockingJudge(STATION, tol)
    judge.update(0.0, _state_at(0.03, 0.015, 0.0, 0.01))
    judge.update(0.1, _state_at(0.004, 0.015, 0.0, 0.01))  # 15 mm lateral: misaligned
    for k in range(20):  # sliding into alignment while touching does not make it a dock
        judge.update(0.2 + 0.1 * k, _state_at(0.0, 0.0))
    assert judge.docked_time_s is None and judge.failure is None
    assert judge.contacts[0].why.startswith("contact_misaligned")
    judge.update(2.5, _state_at(0.02, 0.0))  # 20 mm back: not yet separated (window top 5 mm)
    assert judge.contacts[0].end_s is None
    judge.update(2.6, _state_at(0.03, 0.0))
    assert judge.contacts[0].end_s == 2.6
    for k in range(50):
        gap = max(0.03 - 0.001 * k, 0.0)
        judge.update(3.0 + 0.1 * k, _state_at(gap, 0.0, 0.0, 0.01 if gap > 0 else 0.0))
    assert len(judge.contacts) == 2 and judge.contacts[1].accepted
    assert judge.docked_time_s == pytest.approx(judge.contacts[1].start_s + 1.0, abs=0.11)
    assert judge.first_contact_time_s == 0.1  # the first touch, for the steady-state window


def test_a_fast_touch_outside_a_mating_attempt_is_unsafe():
    judge = DockingJudge(STATION)
    judge.update(0.0, _state_at(0.02, 0.0, 0.0, 0.08), mating_attempt=False)
    judge.update(0.1, _state_at(0.004, 0.0, 0.0, 0.08), mating_attempt=False)
    assert len(judge.unsafe_contacts) == 1
    slow = DockingJudge(STATION)
    slow.update(0.0, _state_at(0.004, 0.02, 0.0, 0.01), mating_attempt=False)
    assert slow.unsafe_contacts == [] and len(slow.missed_contacts) == 1
    mating = DockingJudge(STATION)
    mating.update(0.0, _state_at(0.004, 0.0, 0.0, 0.08), mating_attempt=True)
    assert mating.unsafe_contacts == [] and len(mating.missed_contacts) == 1


def test_the_footprint_circle_skips_no_collision():
    """station_collision with its bounding-circle quick test against the plain test of every
    part (the circle made infinite), on random states around the station and through it."""
    import drake_dock.station.docking as docking
    from drake_dock.vehicle.dynamics import VehicleParams

    vehicle = VehicleParams()
    rng = np.random.default_rng(3)
    states = np.column_stack(
        [
            rng.uniform(-0.6, 1.2, 20000),
            rng.uniform(-0.9, 0.9, 20000),
            rng.uniform(-np.pi, np.pi, 20000),
            np.zeros((3, 20000)).T,
        ]
    )
    quick = [docking.station_collision(s, vehicle, False) for s in states]
    cx, cy, _ = docking.FOOTPRINT_CIRCLE_S
    plain_circle = (cx, cy, np.inf)
    try:
        docking.FOOTPRINT_CIRCLE_S = plain_circle
        plain = [docking.station_collision(s, vehicle, False) for s in states]
    finally:
        docking.FOOTPRINT_CIRCLE_S = (cx, cy, _)
    assert quick == plain
    hits = sum(result is not None for result in plain)
    assert 1000 < hits < 19000  # both outcomes are sampled
    # The circle holds every vertex of every part.
    for _, polygon in docking.STATION_FOOTPRINT_S:
        for vx, vy in polygon:
            assert np.hypot(vx - cx, vy - cy) <= docking.FOOTPRINT_CIRCLE_S[2] + 1e-12


def test_out_of_reach_skips_nothing_the_judge_would_see():
    """Two judges on the same random trajectories (from up to 0.8 m out toward the seat, into
    it, past the frame, away again): one with the out-of-reach shortcut, one that judges every
    sample. They must agree on every contact, the dwell, the dock and the failure after every
    sample."""
    rng = np.random.default_rng(11)
    skipped = judged = contacts = ends = 0
    for episode in range(40):
        quick = DockingJudge(STATION, DockingTolerances(dwell_s=0.3))
        plain = DockingJudge(STATION, DockingTolerances(dwell_s=0.3))
        plain._out_of_reach = lambda x6: False
        # A wandering walk from up to 1.2 m out toward the seat and back, with random aim.
        gap, lateral, yaw = rng.uniform(0.05, 0.8), rng.uniform(-0.08, 0.08), rng.uniform(-8, 8)
        closing = rng.uniform(0.005, 0.2)
        for k in range(400):
            t = 0.02 * k
            if k == 200:
                closing = -closing  # back off again
            gap -= closing * 0.02
            lateral += rng.normal(0.0, 0.002)
            x6 = _state_at(gap, lateral, yaw, closing, 0.0, 0.0)
            out = quick.update(t, x6, mating_attempt=bool(episode % 2))
            plain.update(t, x6, mating_attempt=bool(episode % 2))
            skipped += out is None
            judged += out is not None
            assert [(c.start_s, c.end_s, c.accepted, c.why) for c in quick.contacts] == [
                (c.start_s, c.end_s, c.accepted, c.why) for c in plain.contacts
            ]
            assert (quick.mated_since_s, quick.docked_time_s, quick.failure) == (
                plain.mated_since_s,
                plain.docked_time_s,
                plain.failure,
            )
            if quick.finished:
                break
        contacts += len(plain.contacts)
        ends += plain.finished
    # Both paths taken, and contacts, docks or failures among the trajectories.
    assert skipped > 1000 and judged > 1000 and contacts > 5 and ends > 2
