"""Where the closed loop's main thread spends its time: each stage's own wall time per simulated
second over one episode.

Light wrappers time the per-step and per-update methods of the simulated robot's and the
autonomy's systems, the renderer's draws, the noise models and the waits for the perception
workers (by worker function); a wrapped call's time excludes the wrapped calls inside it.
cProfile would distort the many small calls (the forces are evaluated 1000 times a simulated
second). Prints one line per stage, most expensive first, and the sum.

    python scripts/profile_loop.py --scenario diagrams/sim.yaml --seed 0 --duration 40
    python scripts/profile_loop.py --duration 10     # the bench's window: the first 10 s
"""

from __future__ import annotations

import argparse
import collections
import importlib
import sys
import time

# (module, class or None for every class defined there, methods or None for its _methods).
TARGETS = (
    ("drake_dock.systems.rgbd_camera", "SampledRgbdCamera", ("_calc_color_window",)),
    ("drake_dock.systems.blob_detector", "BlobDetector", ("_update",)),
    ("drake_dock.systems.mpvs_controller", "MpvsController", ("_update",)),
    ("drake_dock.systems.pipelined_preprocessor", "PipelinedPointCloudPreprocessor", ("_update",)),
    ("drake_dock.systems.gicp_tracker", "GicpTracker", ("_update",)),
    ("drake_dock.systems.goicp_initializer", "GoIcpInitializer", ("_update",)),
    ("drake_dock.systems.thruster_allocation", "ThrusterAllocation", ("_calc_planar_wrench",)),
    ("drake_dock.systems.docking_contact", "DockingContact", ("_calc",)),
    ("drake_dock.systems.disturbance_force", "DisturbanceForce", ("_calc",)),
    ("drake_dock.systems.thruster_actuator", "ThrusterActuator", None),
    ("drake_dock.systems.odometry_sensor", "OdometrySensor", None),
    ("drake_dock.systems.docking_supervisor", "DockingSupervisor", None),
    ("drake_dock.systems.hybrid_weight_scheduler", "HybridWeightScheduler", None),
    ("drake_dock.systems.blind_brake", "BlindBrake", None),
    ("drake_dock.systems.thruster_monitor", "ThrusterMonitor", None),
    ("drake_dock.systems.proximity_guard", "ProximityGuard", None),
    ("drake_dock.systems.state_at_frame_time", None, None),
    ("drake_dock.sim.rendering", "RgbdRenderer", ("color_rgba", "color_rgba_window", "depth")),
)


class StageTimer:
    """Own wall time and calls per wrapped name."""

    def __init__(self):
        self.own = collections.Counter()
        self.calls = collections.Counter()
        self._stack: list[float] = []

    def wrap(self, name, function):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            self._stack.append(0.0)
            try:
                return function(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - start
                inner = self._stack.pop()
                self.own[name] += elapsed - inner
                self.calls[name] += 1
                if self._stack:
                    self._stack[-1] += elapsed

        return timed

    def instrument(self) -> None:
        for module_name, class_name, methods in TARGETS:
            module = importlib.import_module(module_name)
            classes = (
                [getattr(module, class_name)]
                if class_name
                else [
                    v
                    for v in vars(module).values()
                    if isinstance(v, type) and v.__module__ == module_name
                ]
            )
            for cls in classes:
                names = methods or [
                    n
                    for n, v in vars(cls).items()
                    if callable(v) and n.startswith("_") and not n.startswith("__")
                ]
                missing = [name for name in names if not hasattr(cls, name)]
                if missing:  # a renamed method would drop out of the profile unnoticed
                    raise SystemExit(
                        f"profile_loop: {cls.__name__} has no {', '.join(missing)}; update TARGETS"
                    )
                for name in names:
                    setattr(cls, name, self.wrap(f"{cls.__name__}.{name}", getattr(cls, name)))
        self._instrument_noise_and_workers()

    def _instrument_noise_and_workers(self) -> None:
        from drake_dock.sim import sensor_noise, stereo_depth
        from drake_dock.station import docking
        from drake_dock.util import worker_process

        stereo_depth.add_stereo_depth_noise = self.wrap(
            "stereo depth noise", stereo_depth.add_stereo_depth_noise
        )
        sensor_noise.add_color_noise = self.wrap("colour noise", sensor_noise.add_color_noise)
        camera = importlib.import_module("drake_dock.systems.rgbd_camera")
        if hasattr(camera, "add_color_noise"):
            camera.add_color_noise = self.wrap("colour noise", camera.add_color_noise)
        docking.DockingJudge.update = self.wrap("judge", docking.DockingJudge.update)
        process = worker_process.WorkerProcess
        init, receive, timer = process.__init__, process._receive, self

        def named_init(self, function, *args, **kwargs):
            init(self, function, *args, **kwargs)
            inner = getattr(function, "func", function)
            self._profile_name = "wait for " + getattr(inner, "__qualname__", str(inner))

        def timed_receive(self):
            return timer.wrap(self._profile_name, receive)(self)

        process.__init__ = named_init
        process._receive = timed_receive


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="diagrams/sim.yaml")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=40.0, help="simulated seconds at most")
    args = parser.parse_args(argv)
    timer = StageTimer()
    timer.instrument()
    from drake_dock.config.scenario import ScenarioError, load_scenario
    from drake_dock.evaluation.episode import prepare_scenario, run_episode

    try:
        scenario, _ = prepare_scenario(load_scenario(args.scenario), seed=args.seed)
    except ScenarioError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    scenario.max_duration_s = args.duration
    result = run_episode(scenario, plots=False)
    simulated = float(result.log.times[-1])
    print(
        f"{simulated:.1f} simulated s, real-time factor {result.metrics['real_time_factor']:.3f},"
        f" outcome {result.metrics['outcome']}"
    )
    for name, seconds in timer.own.most_common():
        print(f"{name:55s} {timer.calls[name]:7d} {1e3 * seconds / simulated:7.1f} ms/sim-s")
    total = 1e3 * sum(timer.own.values()) / simulated
    print(f"{'all wrapped stages':55s} {'':7s} {total:7.1f} ms/sim-s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
