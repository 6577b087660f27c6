"""Timing of pipeline stages: medians and p95 over repeated runs (``drake-dock bench``)."""

import copy
import dataclasses
import multiprocessing
import os
import shutil
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from drake_dock.evaluation.control_bench import STAGE_BENCHMARKS
from drake_dock.evaluation.episode import measure_real_time_factor
from drake_dock.evaluation.pose_experiment import perception_stage_timings
from drake_dock.evaluation.timing import (
    MACHINE_WORKLOADS,
    StageTiming,
    machine_baseline,
    time_calls,
)
from drake_dock.perception.blobs import detect_fiducials
from drake_dock.sim.rendering import RgbdRenderer, render_frame
from drake_dock.sim.sensor_noise import add_color_noise
from drake_dock.sim.stereo_depth import depth_noise_model


def bench_render(scenario, repeats: int = 30) -> dict[str, StageTiming]:
    """ms per noise-free RGB-D frame (colour + depth) at the scenario's camera and at half size,
    and with the other render engine when it can run here."""
    results = {}
    for label, factor in (("render", 1.0), ("render_half_resolution", 0.5)):
        camera = scenario.camera.scaled(factor)
        results[label] = StageTiming(_render_samples(_with_camera(scenario, camera), repeats))
    if gl_available():
        # The other engine in a fresh process: VTK and GL contexts do not mix in one process
        # (GLX BadAccess after a VTK render).
        other = "vtk" if scenario.camera.renderer == "gl" else "gl"
        camera = dataclasses.replace(scenario.camera, renderer=other)
        samples = in_fresh_process(_render_samples, _with_camera(scenario, camera), repeats)
        results[f"render_{other}"] = StageTiming(samples)
    return results


def _render_samples(scenario, repeats: int) -> list[float]:
    """ms per frame of ``repeats`` renders from poses in view of the station."""

    renderer = RgbdRenderer(scenario)
    poses = _poses_in_view(repeats + 2)
    return time_calls(lambda i: renderer.render(*poses[i]), repeats).samples_ms


def in_fresh_process(function, *args):
    """``function(*args)`` in a new (spawned) Python process; its return value."""

    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(function, *args).result()


def gl_available() -> bool:
    """Whether the GL renderer can run here (an X display, or Xvfb to start one)."""

    return bool(os.environ.get("DISPLAY")) or shutil.which("Xvfb") is not None


def camera_variants(scenario) -> dict:
    """{engine: scenario} of the render engines whose closed-loop real-time factor bench
    reports: VTK and (when it can run here) GL, the scenario's own among them."""
    variants = {}
    for engine in ["vtk"] + (["gl"] if gl_available() or scenario.camera.renderer == "gl" else []):
        variants[engine] = _with_camera(
            scenario, dataclasses.replace(scenario.camera, renderer=engine)
        )
    return variants


def bench_noise(scenario, repeats: int = 30) -> StageTiming:
    """ms to add depth + colour noise to one frame at the scenario's camera resolution: the
    camera's depth error model (stereo in diagrams/sim.yaml) on a render at 1.5 m."""

    rng = np.random.default_rng(0)
    frame = render_frame(scenario, (1.5, 0.1, 0.05))
    depth_noise = depth_noise_model(scenario.camera, scenario.noise)
    rgba = np.concatenate([frame.color, np.full(frame.depth.shape + (1,), 255, np.uint8)], axis=2)

    def once(_):
        depth_noise(frame.depth, rng)
        add_color_noise(rgba, scenario.noise, rng)

    return time_calls(once, repeats)


def _poses_in_view(n: int) -> list[tuple[float, float, float]]:
    rng = np.random.default_rng(1)
    return [
        (float(rng.uniform(1.2, 2.1)), float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-0.1, 0.1)))
        for _ in range(n)
    ]


def _with_camera(scenario, camera):

    s = copy.deepcopy(scenario)
    s.camera = camera
    return s


def bench_all(scenario, repeats: int = 30, progress=None, loop_runs: int = 3) -> dict:
    """Every stage that exists; the contract's bench.json layout. The closed loop's real-time
    factor is the median of ``loop_runs`` runs per render engine, each in a fresh process."""
    say = progress or (lambda _msg: None)
    stages: dict[str, StageTiming] = {}
    say("timing the machine baseline ...")
    baseline_before = machine_baseline()
    say("timing render ...")
    stages.update(bench_render(scenario, repeats))
    say("timing noise ...")
    stages["noise"] = bench_noise(scenario, repeats)
    say("timing preprocess, goicp, gicp ...")
    stages.update(bench_perception_stages(scenario, repeats))
    for name, function in _optional_stage_benchmarks():
        say(f"timing {name} ...")
        stages[name] = function(scenario, repeats)
    by_camera, runs = {}, {}
    for label, variant in camera_variants(scenario).items():
        say(f"timing the closed loop ({label}, {loop_runs} runs) ...")
        # Each in its own process: one render engine kind per process (see bench_render).
        runs[label] = [
            in_fresh_process(measure_real_time_factor, variant) for _ in range(loop_runs)
        ]
        by_camera[label] = float(np.median(runs[label]))
    real_time_factor = by_camera[scenario.camera.renderer]
    baseline = _baseline_entry(baseline_before, machine_baseline())
    return {
        "machine_baseline": baseline,
        "stages": {
            name: {**timing.as_dict(), "over_baseline": timing.median_ms / baseline["blas_ms"]}
            for name, timing in stages.items()
        },
        "real_time_factor": real_time_factor,
        "real_time_factor_by_camera": by_camera,
        "real_time_factor_runs": runs,
    }


def _baseline_entry(before: dict[str, float], after: dict[str, float]) -> dict:
    """bench.json's machine_baseline: each workload's time before and after the stages [ms],
    their mean (the figure the stages are divided by), and what the workloads are."""
    entry = {key: 0.5 * (before[key] + after[key]) for key in MACHINE_WORKLOADS}
    entry.update({f"{key}_before": before[key] for key in MACHINE_WORKLOADS})
    entry.update({f"{key}_after": after[key] for key in MACHINE_WORKLOADS})
    entry["workloads"] = dict(MACHINE_WORKLOADS)
    return entry


def bench_perception_stages(scenario, repeats: int) -> dict[str, StageTiming]:
    """preprocess, goicp (full SO(3) and planar prior) and gicp, on noisy renders at 2.1 m."""

    times = perception_stage_timings(scenario, max(3, min(repeats, 10)))
    return {
        name: StageTiming([1000.0 * t for t in values])
        for name, values in times.items()
        if not name.endswith("_failures")
    }


def bench_blobs(scenario, repeats: int) -> StageTiming:
    """ms per full-frame fiducial detection on a noisy render at 1.5 m."""

    frame = render_frame(scenario, (1.5, 0.1, 0.05))
    rng = np.random.default_rng(0)
    images = [add_color_noise(frame.color, scenario.noise, rng) for _ in range(4)]
    K = scenario.camera.intrinsics()
    return time_calls(lambda i: detect_fiducials(images[i % 4], K, scenario.blobs), repeats)


def _optional_stage_benchmarks():
    """Stage benchmarks of the perception and control packages: (name, function) pairs."""

    return [("blobs", bench_blobs), *STAGE_BENCHMARKS]
