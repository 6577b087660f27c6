"""The optional GL renderer (camera.renderer: gl) on a private Xvfb: same depth and fiducial
positions as the VTK renderer, and its station-first scene the same pixels as the plain one. GL
runs in a fresh process without DISPLAY (one engine kind per process), VTK in this one."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from drake_dock.config.features import BlobDetectorConfig
from drake_dock.config.scenario import Scenario
from drake_dock.perception.blobs import detect_fiducials
from drake_dock.sim.rendering import RgbdRenderer

POSE = (1.2, 0.1, float(np.deg2rad(4.0)))

SCRIPT = """
import dataclasses, json, os, sys
import numpy as np
from drake_dock.sim.rendering import RgbdRenderer
from drake_dock.config.scenario import Scenario
scenario = Scenario()
scenario.camera = dataclasses.replace(scenario.camera.scaled(0.5), renderer="gl")
pose = json.loads(sys.argv[1])
frame = RgbdRenderer(scenario).render(*pose)
# The simulation's own models, drawn in registration order (no station-first variant).
plain = RgbdRenderer(scenario, station_drawn_first=False).render(*pose)
np.savez(sys.argv[2], color=frame.color, depth=frame.depth, plain_color=plain.color,
         plain_depth=plain.depth)
print("DISPLAY=" + os.environ.get("DISPLAY", ""))
names = [open(f"/proc/self/task/{t}/comm").read() for t in os.listdir("/proc/self/task")]
print("LLVMPIPE_THREADS=%d" % sum(name.startswith("llvmpipe") for name in names))
"""


def _features(color, K):
    return np.asarray(detect_fiducials(color, K, BlobDetectorConfig()).s_px, dtype=float)


@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="Xvfb is not installed (make setup)")
def test_gl_renderer_matches_vtk_without_a_display(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "LP_NUM_THREADS")}
    out = tmp_path / "gl.npz"
    run = subprocess.run(
        [sys.executable, "-c", SCRIPT, json.dumps(POSE), str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert "DISPLAY=:" in run.stdout  # a private Xvfb was started
    # Software GL (Mesa's llvmpipe, no GPU here) runs two threads per core, not Mesa's one.
    threads = int(run.stdout.split("LLVMPIPE_THREADS=")[1].split()[0])
    if threads:
        assert threads == min(2 * len(os.sched_getaffinity(0)), 32)
    gl = np.load(out)
    # The station-first GL scene (textured station, rendering.gl_station_sdf) draws the pixels
    # of the plain models.
    assert np.abs(gl["color"].astype(int) - gl["plain_color"].astype(int)).max() <= 1
    np.testing.assert_array_equal(gl["depth"], gl["plain_depth"])
    scenario = Scenario()
    scenario.camera = scenario.camera.scaled(0.5)
    vtk = RgbdRenderer(scenario).render(*POSE)
    both = np.isfinite(vtk.depth) & np.isfinite(gl["depth"]) & (vtk.depth > 0) & (gl["depth"] > 0)
    assert both.mean() > 0.5
    assert np.median(np.abs(vtk.depth[both] - gl["depth"][both])) < 1e-3
    f_vtk, f_gl = _features(vtk.color, vtk.K), _features(gl["color"], vtk.K)
    assert np.isfinite(f_vtk).all() and np.isfinite(f_gl).all()
    np.testing.assert_allclose(f_gl, f_vtk, atol=0.5)
