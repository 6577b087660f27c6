"""The synthetic closed loop (RK4 plant, perfect features) docks in each weighting mode within the
project's targets (softmax), judged from ground truth."""

import dataclasses

import numpy as np
import pytest

from drake_dock.config.control import ControlConfig
from drake_dock.control.supervisor_logic import Phase
from drake_dock.control.synthetic_loop import run_synthetic_docking


@pytest.mark.parametrize("mode", ["softmax", "ratio", "discrete"])
def test_docks_from_1_9_m_in_each_mode(mode):
    result = run_synthetic_docking(mode, start=(1.9, 0.25, np.radians(5.0)), max_time_s=60.0)
    assert result.success, result.abort_reason
    assert result.docking_duration_s <= 40.0
    assert result.sse_features_px <= 5.0
    assert result.sse_position_m <= 0.005
    assert result.sse_attitude_deg <= 0.5
    # The episode went through every phase in order and the hybrid phase really blended.
    phases = result.phases
    assert phases[0] == Phase.ALIGN and phases[-1] == Phase.DOCKED
    assert np.all(np.diff(phases) >= 0)
    in_dock = phases == Phase.DOCK
    assert result.weights[in_dock, 1].max() > 0.5  # IBVS weight active in DOCK
    np.testing.assert_array_equal(
        result.weights[phases == Phase.ALIGN], [[1.0, 0.0]] * int(np.sum(phases == Phase.ALIGN))
    )
    assert np.all(np.abs(result.commands) <= 1.0)
    assert np.median(result.solve_ms) < 100.0


def test_pbvs_baseline_docks_too():
    cfg = dataclasses.replace(ControlConfig(), controller="pbvs")
    result = run_synthetic_docking("softmax", control=cfg, max_time_s=60.0)
    assert result.success, result.abort_reason
