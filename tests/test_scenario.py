"""Scenario files: contract keys load, bad files give one-line errors naming key and file."""

import numpy as np
import pytest
from cli_process import run_cli

from drake_dock.config.scenario import ScenarioError, draw_initial_pose, load_scenario
from drake_dock.util.paths import DIAGRAMS_DIR


def test_default_scenario_has_the_contract_keys():
    scenario = load_scenario(DIAGRAMS_DIR / "sim.yaml")
    assert scenario.weighting.mode == "softmax"
    assert scenario.noise.depth_sigma_at_1m > 0
    assert len(scenario.randomize.x) == 2
    assert scenario.max_duration_s > 0
    # Robot start 1.5-2.1 m from the station, as the foundation issue asks.
    start = np.array([scenario.robot_initial_pose.x, scenario.robot_initial_pose.y])
    station = np.array([scenario.station_pose.x, scenario.station_pose.y])
    assert 1.5 <= np.linalg.norm(start - station) <= 2.1


def test_overrides_from_a_yaml_string():
    scenario = load_scenario(
        DIAGRAMS_DIR / "sim.yaml", data="seed: 9\nweighting: {mode: ratio}\nmax_duration_s: 5"
    )
    assert (scenario.seed, scenario.weighting.mode, scenario.max_duration_s) == (9, "ratio", 5.0)


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("noise: {depth_sigma_at_1m: 0.1, bogus: 2}\n", "noise.bogus"),
        ("seed: abc\n", "seed"),
        ("robot_initial_pose: {x: 1, yaw: 3}\n", "robot_initial_pose.yaw"),
        ("weighting: {mode: fastest}\n", "weighting.mode"),
        ("randomize: {x: [2, 1]}\n", "randomize.x"),
        ("noise: {dropout: 1.5}\n", "noise.dropout"),
        ("station_pose: [1, 2]\n", "station_pose"),
        ("a: [\n", "not valid YAML"),
        ("perception: {gicp: {backend: pcl}}\n", "perception.gicp.backend"),
        ("control: {solver: cplex}\n", "control.solver"),
        ("camera: {renderer: ospray}\n", "camera.renderer"),
    ],
)
def test_bad_files_name_the_key_and_the_file(tmp_path, text, fragment):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    message = str(error.value)
    assert fragment in message
    assert str(path) in message
    assert "\n" not in message


def test_missing_file_is_a_scenario_error(tmp_path):
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "nope.yaml")


def test_randomized_start_is_drawn_within_the_ranges():
    scenario = load_scenario(DIAGRAMS_DIR / "sim.yaml")
    rng = np.random.default_rng(0)
    poses = [draw_initial_pose(scenario, rng) for _ in range(200)]
    xs = [p.x for p in poses]
    assert scenario.randomize.x[0] <= min(xs) and max(xs) <= scenario.randomize.x[1]
    assert max(xs) - min(xs) > 0.5 * (scenario.randomize.x[1] - scenario.randomize.x[0])


def test_cli_reports_a_bad_scenario_in_one_line_without_traceback(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("noise: {sigma: 1}\n")
    result = run_cli("view", "--scenario", str(path), "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "noise.sigma" in result.stderr and str(path) in result.stderr
