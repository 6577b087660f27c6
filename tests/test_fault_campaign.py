"""``drake-dock faults``: every fault kind as a campaign on the same seeds, summarised per kind in
faults.md / faults.csv / faults.png; a tiny low-resolution scenario keeps it fast (the point is
the bookkeeping, not docking)."""

import csv

import pytest

from drake_dock.config.scenario import load_scenario, validate_scenario
from drake_dock.evaluation.fault_campaign import (
    VARIANT_NAMES,
    VARIANTS,
    variant_row,
    variant_scenario,
)
from drake_dock.evaluation.metrics import OUTCOMES

# 320 x 240 like test_campaign's NEAR; 2 s of simulated time per episode.
TINY = """
camera: {width: 320, height: 240, fx: 250.0, fy: 250.0, cx: 160.0, cy: 120.0, rate_hz: 15.0}
perception: {preprocess: {pixel_stride: 2}}
robot_initial_pose: {x: 1.45, y: 0.03, yaw_deg: 2.0}
max_duration_s: 2.0
control: {max_solve_time_s: 1000000.0}
"""


def test_every_variant_is_a_valid_scenario_and_every_kind_is_in_the_suite():
    base = load_scenario(data=TINY)
    for variant in VARIANTS:
        validate_scenario(variant_scenario(base, variant), source=variant.name)
    kinds = {fault.kind for variant in VARIANTS for fault in variant.faults}
    from drake_dock.config.faults import FAULT_KINDS

    assert kinds == set(FAULT_KINDS)
    assert {v.name for v in VARIANTS if v.expect == "safe_abort"} == {
        "thruster_stuck_on",
        "odometry_loss",
        "estimate_offset",
    }


def test_a_variant_row_shares_its_outcomes():
    variant = next(v for v in VARIANTS if v.name == "camera_freeze")
    rows = [
        {"outcome": "docked", "success": True, "docking_duration_s": 30.0, "attempts": 1},
        {
            "faults": "camera_freeze 12.0-12.4 s",
            "outcome": "docked_after_retry",
            "success": True,
            "docking_duration_s": 50.0,
            "attempts": 2,
            "abort_reason": None,
        },
        {"outcome": "safe_abort", "success": False, "abort_reason": "camera_stale", "attempts": 3},
        {
            "outcome": "unsafe",
            "success": False,
            "abort_reason": "timeout",
            "attempts": 1,
            "unsafe_reasons": "['thrust on stale odometry at 3.10 s']",
        },
    ]
    row = variant_row(variant, rows)
    assert row["episodes"] == 4 and row["expected_share"] == 0.5 and row["struck"] == 1
    assert sum(row[f"share_{name}"] for name in OUTCOMES) == pytest.approx(1.0)
    assert row["docking_duration_s"] == 40.0 and row["attempts"] == 1.5
    assert row["abort_reasons"] == "camera_stale 1; timeout 1"
    assert row["unsafe_reasons"] == "thrust on stale odometry 1"


def test_the_command_writes_the_tables(tmp_path):
    from drake_dock.cli import main

    scenario = tmp_path / "tiny.yaml"
    scenario.write_text(TINY)
    out = tmp_path / "faults"
    kinds = ["baseline", "camera_blackout"]
    code = main(
        [
            "faults",
            "--scenario",
            str(scenario),
            "--episodes-per-fault",
            "1",
            "--out",
            str(out),
            "--kinds",
            *kinds,
            "--workers",
            "1",
        ]
    )
    assert code == 0
    for name in ("faults.md", "faults.csv", "faults.png", "faults.json"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader(open(out / "faults.csv")))
    assert [r["variant"] for r in rows] == kinds
    for r in rows:
        assert int(r["episodes"]) == 1
        assert sum(float(r[f"share_{name}"]) for name in OUTCOMES) == pytest.approx(1.0)
        assert float(r["share_crash"]) == 0.0  # the episodes ran (2 s: timeout, no docking)
    # Each kind is a resumable campaign of its own.
    assert (out / "camera_blackout" / "episodes.csv").is_file()
    assert "| camera_blackout |" in (out / "faults.md").read_text()
    # 2 s episodes: the blackout, drawn to start in DOCK (>= 10 s), never struck.
    assert [int(r["struck"]) for r in rows] == [0, 0]


def test_an_episode_names_the_faults_that_struck_before_its_end():
    from drake_dock.evaluation.episode import fault_windows
    from drake_dock.sim.faults import DrawnFault

    faults = [DrawnFault("camera_freeze", 12.0, 12.4), DrawnFault("lighting", 20.0, 50.0)]
    faults.append(DrawnFault("odometry_jump", 30.0, 30.0))
    assert fault_windows(faults, 25.0) == "camera_freeze 12.0-12.4 s; lighting 20.0-25.0 s"
    assert fault_windows(faults, 5.0) == ""


def test_an_unknown_kind_is_a_user_error(tmp_path, capsys):
    from drake_dock.cli import main

    scenario = tmp_path / "tiny.yaml"
    scenario.write_text(TINY)
    args = ["faults", "--scenario", str(scenario), "--episodes-per-fault", "1", "--kinds", "fog"]
    assert main(args) == 2
    assert "fog" in capsys.readouterr().err
    assert "baseline" in VARIANT_NAMES
