"""Campaigns: rows never lost, resume, summary keys; Ray (local) gives the process pool's rows."""

import json
import math
import textwrap

import pytest
from cli_process import run_cli
from pydrake.common.yaml import yaml_dump_typed

from drake_dock.config.scenario import load_scenario
from drake_dock.evaluation.campaign import read_rows, run_campaign, summarise
from drake_dock.evaluation.metrics import METRIC_KEYS

# Tiny, short episodes: the point is the bookkeeping, not docking. The over-time fallback of the
# controller is disabled so that machine load cannot change an episode (see campaign.py).
TINY = """
camera: {width: 160, height: 120, fx: 125.0, fy: 125.0, cx: 80.0, cy: 60.0, rate_hz: 10.0}
perception: {preprocess: {pixel_stride: 1}}
randomize: {x: [1.5, 2.0], y: [-0.3, 0.3], yaw_deg: [-8.0, 8.0]}
max_duration_s: 1.0
control: {max_solve_time_s: 1000000.0}
"""
# Wall-clock figures differ between runs by nature.
TIMING_KEYS = {
    "goicp_runtime_s",
    "mpc_solve_ms_median",
    "mpc_solve_ms_p95",
    "real_time_factor",
    "wall_time_s",
}


@pytest.fixture(scope="module")
def tiny_yaml(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenario") / "tiny.yaml"
    path.write_text(TINY)
    return yaml_dump_typed(load_scenario(path))


def _comparable(row):
    return {k: v for k, v in row.items() if k not in TIMING_KEYS and k != "error"}


def _assert_rows_equal(a, b):
    assert len(a) == len(b)
    for row_a, row_b in zip(a, b):
        ca, cb = _comparable(row_a), _comparable(row_b)
        for key in ca:
            va, vb = ca[key], cb[key]
            if isinstance(va, float) and isinstance(vb, float):
                assert math.isclose(va, vb, rel_tol=1e-9, abs_tol=1e-12), key
            else:
                assert va == vb, key


def test_ray_local_campaign_matches_the_process_pool(tiny_yaml, tmp_path):
    pytest.importorskip("ray")
    pool = run_campaign(tiny_yaml, episodes=4, out=tmp_path / "pool", base_seed=11, workers=2)
    ray_summary = run_campaign(
        tiny_yaml, episodes=4, out=tmp_path / "ray", base_seed=11, workers=2, ray_address="local"
    )
    rows_pool = read_rows(tmp_path / "pool" / "episodes.csv")
    rows_ray = read_rows(tmp_path / "ray" / "episodes.csv")
    assert [r["episode"] for r in rows_pool] == list(range(4))
    assert all(r["error"] is None for r in rows_pool), [r["error"] for r in rows_pool]
    _assert_rows_equal(rows_pool, rows_ray)
    # Different seeds draw different starts.
    assert len({r["start_x"] for r in rows_pool}) == 4
    for summary in (pool, ray_summary):
        assert summary["episodes"] == 4
        assert {"episodes", "success_rate"} <= set(summary)
        assert set(METRIC_KEYS) - {"success", "abort_reason"} <= set(summary)
    assert (tmp_path / "pool" / "campaign.png").exists()
    on_disk = json.loads((tmp_path / "pool" / "summary.json").read_text())
    assert on_disk["episodes"] == 4


def test_campaign_resumes_and_records_crashes(tiny_yaml, tmp_path, monkeypatch):
    import drake_dock.evaluation.campaign as campaign

    calls = []
    real = campaign.run_one_episode

    def flaky(scenario_yaml, episode, base_seed, mode):
        calls.append(episode)
        if episode == 1:
            raise_in_episode = "seed: [not, a, number]"  # a scenario the worker cannot load
            return real(raise_in_episode, episode, base_seed, mode)
        row = {key: None for key in campaign.ROW_KEYS}
        row.update(
            episode=episode,
            seed=base_seed + episode,
            success=True,
            mode="softmax",
            docking_duration_s=20.0 + episode,
        )
        return row

    monkeypatch.setattr(campaign, "run_one_episode", flaky)
    out = tmp_path / "c"
    run_campaign(tiny_yaml, episodes=2, out=out, workers=1)
    rows = read_rows(out / "episodes.csv")
    assert [r["episode"] for r in rows] == [0, 1]
    assert rows[1]["success"] is False and rows[1]["abort_reason"] == "crashed"
    assert rows[1]["error"]
    # Resume to 4 episodes: only 2 and 3 run again; the progress starts at the 2 it has.
    calls.clear()
    progress = []
    summary = run_campaign(
        tiny_yaml, episodes=4, out=out, workers=1, progress=lambda *a: progress.append(a)
    )
    assert calls == [2, 3]
    assert progress == [(2, 4), (3, 4), (4, 4)]
    assert summary["episodes"] == 4 and summary["success_rate"] == 0.75
    assert summary["docking_duration_s"] == 22.0
    # This run's pace: the two episodes it ran, not the resumed ones.
    pace = summary["throughput"]
    assert pace["episodes_run"] == 2 and pace["workers"] == 1 and pace["wall_s"] > 0
    assert pace["episodes_per_hour"] == pytest.approx(3600 * 2 / pace["wall_s"])
    # The crashed episode is the one failure in failures.md, with its error.
    failures = (out / "failures.md").read_text()
    assert failures.startswith("# Failures: 1 of 4 episodes")
    assert "| 1 | " in failures and "crash" in failures
    # Run again when finished: nothing runs, the outputs are written anew.
    calls.clear()
    again = run_campaign(tiny_yaml, episodes=4, out=out, workers=1)
    assert calls == [] and again["throughput"]["episodes_run"] == 0
    assert again["throughput"]["episodes_per_hour"] is None
    # A report of an unfinished campaign: its 4 episodes of 6 planned, none run.
    report = run_campaign(tiny_yaml, episodes=6, out=out, workers=1, report_only=True)
    assert calls == [] and report["episodes"] == 4 and report["episodes_planned"] == 6
    assert len(read_rows(out / "episodes.csv")) == 4


# Real dockings, short: a low-resolution camera and starts 5-15 cm from the aligned pose.
NEAR = """
camera: {width: 320, height: 240, fx: 250.0, fy: 250.0, cx: 160.0, cy: 120.0, rate_hz: 15.0}
perception: {preprocess: {pixel_stride: 2}}
randomize: {x: [1.41, 1.5], y: [-0.06, 0.06], yaw_deg: [-3.0, 3.0]}
max_duration_s: 40.0
"""


def test_a_short_real_campaign_docks_and_summarises_real_successes(tmp_path):
    path = tmp_path / "near.yaml"
    path.write_text(NEAR)
    summary = run_campaign(
        yaml_dump_typed(load_scenario(path)), episodes=2, out=tmp_path / "c", workers=2
    )
    rows = read_rows(tmp_path / "c" / "episodes.csv")
    assert [r["error"] for r in rows] == [None, None]
    assert all(r["success"] for r in rows), [r["abort_reason"] for r in rows]
    durations = sorted(r["docking_duration_s"] for r in rows)
    assert 5.0 < durations[0] and durations[1] < 40.0
    assert summary["success_rate"] == 1.0
    assert summary["docking_duration_s"] == pytest.approx(sum(durations) / 2)
    assert summary["sse_lateral_m"] < 0.01
    assert summary["outcomes"]["docked"] + summary["outcomes"]["docked_after_retry"] == 2
    assert summary["unsafe_episodes"] == 0


def test_summary_of_no_successes_has_none_medians():
    summary = summarise([{"success": False, "abort_reason": "timeout", "sse_features_px": None}])
    assert summary["success_rate"] == 0.0 and summary["sse_features_px"] is None
    assert summary["sse_features_detected_px"] is None and summary["magnet_capture"] is None


def test_episode_processes_end_with_a_killed_campaign(tmp_path):
    """A campaign's pool workers have die_with_parent as initializer: SIGKILL the parent and the
    worker, busy in a long task, is gone within seconds (it ran on for minutes before)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    parent = textwrap.dedent(
        """
        import multiprocessing, os, sys, time
        from concurrent.futures import ProcessPoolExecutor
        from drake_dock.util.lifetime import die_with_parent

        def task():
            print(os.getpid(), flush=True)
            time.sleep(60)

        if __name__ == "__main__":
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(1, mp_context=context, initializer=die_with_parent) as pool:
                pool.submit(task)
                time.sleep(60)
        """
    )
    script = tmp_path / "campaign_parent.py"  # a file: spawn re-imports the task from it
    script.write_text(parent)
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(proc.stdout.readline())
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            try:  # gone, or a zombie that nobody has reaped yet (its state field is Z)
                with open(f"/proc/{worker}/stat") as stat:
                    if stat.read().rsplit(")", 1)[1].split()[0] == "Z":
                        break
            except FileNotFoundError:
                break
            time.sleep(0.1)
        else:
            os.kill(worker, signal.SIGKILL)
            raise AssertionError("the pool worker outlived its killed parent")
    finally:
        proc.kill()


def test_report_only_without_episodes_is_a_one_line_error(tmp_path):
    missing = tmp_path / "none"
    result = run_cli(
        "campaign",
        "--scenario",
        "diagrams/sim.yaml",
        "--episodes",
        "5",
        "--report-only",
        "--out",
        str(missing),
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "no episodes.csv" in result.stderr and str(missing) in result.stderr
