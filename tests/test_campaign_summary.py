"""Campaign rows and summaries carry the detected-feature error, the first contact and whether
the magnet was on; medians count failed episodes' steady-state errors."""

import pytest

from drake_dock.evaluation.campaign import ROW_KEYS, read_rows, summarise, write_rows


def _row(episode, success, detected, magnet, **kw):
    row = {key: None for key in ROW_KEYS}
    row.update(
        episode=episode,
        success=success,
        abort_reason=None if success else "timeout",
        sse_features_detected_px=detected,
        sse_features_px=detected - 1.0,
        magnet_capture=magnet,
        first_contact_s=30.0 + episode if success else None,
        docking_duration_s=40.0 + episode if success else None,
    )
    row.update(kw)
    return row


def test_rows_carry_the_new_keys_through_the_csv(tmp_path):
    assert {"sse_features_detected_px", "magnet_capture", "first_contact_s"} <= set(ROW_KEYS)
    rows = [_row(0, True, 12.0, True), _row(1, False, 80.0, True)]
    write_rows(tmp_path / "episodes.csv", rows)
    back = read_rows(tmp_path / "episodes.csv")
    assert [r["sse_features_detected_px"] for r in back] == [12.0, 80.0]
    assert [r["magnet_capture"] for r in back] == [True, True]
    assert [r["first_contact_s"] for r in back] == [30, None]


def test_summary_medians_count_failures_and_say_whether_the_magnet_was_on():
    rows = [_row(0, True, 10.0, True), _row(1, True, 14.0, True), _row(2, False, 90.0, True)]
    summary = summarise(rows)
    assert summary["success_rate"] == pytest.approx(2 / 3)
    assert summary["sse_features_detected_px"] == 14.0  # median of 10, 14, 90: failure counted
    assert summary["sse_features_px"] == 13.0
    assert summary["docking_duration_s"] == pytest.approx(40.5)  # docked episodes only
    assert summary["first_contact_s"] == pytest.approx(30.5)
    assert summary["magnet_capture"] is True
    assert summarise([_row(0, True, 1.0, False)])["magnet_capture"] is False
    mixed = [_row(0, True, 1.0, True), _row(1, True, 1.0, False)]
    assert summarise(mixed)["magnet_capture"] == "mixed"
    assert summarise([_row(0, True, 1.0, None)])["magnet_capture"] is None


def test_failures_table_lists_every_failed_or_unsafe_episode_with_its_cause():
    from drake_dock.evaluation.campaign_failures import failures_table

    start = dict(start_x=2.0, start_y=0.0, start_yaw_deg=0.0, seed=0)
    rows = [
        _row(0, True, 9.0, True, outcome="docked", **start),
        _row(1, True, 9.0, True, outcome="docked_after_retry", attempt_results="pose_lost;docked"),
        _row(
            2,
            False,
            9.0,
            True,
            outcome="safe_abort",
            abort_reason="station_not_found",
            attempt_results="fov_slack;station_not_found",
            pose_error_position_m=4.71,
            pose_error_attitude_deg=88.0,
            **start,
        ),
        _row(3, True, 9.0, True, outcome="unsafe", unsafe=True, unsafe_reasons="hull | wall"),
    ]
    table = failures_table(rows, (0.0, 0.0, 0.0))
    lines = table.splitlines()
    assert lines[0] == "# Failures: 2 of 4 episodes"
    assert "docked 1, docked_after_retry 1, safe_abort 1, unsafe 1" in table
    body = [line for line in lines if line.startswith("| 2 ") or line.startswith("| 3 ")]
    assert len(body) == 2 and not any(line.startswith(("| 0 ", "| 1 ")) for line in lines)
    # Episode 2: 2 m straight out on the axis, its camera (-x) on the station (heading off 0).
    assert (
        "| 2.00 / 0 / 0 | safe_abort | station_not_found | fov_slack;station_not_found |"
        in (body[0])
    )
    assert "| 4.710 / 88.0 |" in body[0]
    assert "hull / wall" in body[1]  # a pipe inside a cell does not break the table
