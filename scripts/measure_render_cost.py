"""What a camera frame costs the renderer, near and far from the station.

Times the episode's own renderer (:class:`drake_dock.sim.rendering.RgbdRenderer`: the true camera
and the station as built) from robot poses on the station's axis: a whole colour frame, a depth
frame, a small colour window at the image centre, and the four windows a detector would ask for
around the four fiducials (each grown to hold the principal point, as Drake's cameras must). Each
figure is the median of ``--repeats`` draws from poses a micrometre apart (the same pose would be
served from Drake's cache), printed beside the machine baseline.

    python scripts/measure_render_cost.py
    python scripts/measure_render_cost.py --scenario diagrams/sim.yaml --distances 2.0,1.0,0.5
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def _median_ms(draw, repeats: int) -> float:
    """Median [ms] of ``draw(i)`` for i = 0 .. repeats - 1 (no warm-up: each pose is new)."""
    from drake_dock.evaluation.timing import time_calls

    return time_calls(draw, repeats, warmup=0).median_ms


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="diagrams/sim.yaml")
    parser.add_argument(
        "--distances", default="2.0,1.0,0.5", help="robot x [m] in front of the station, comma list"
    )
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args(argv)
    from drake_dock.config.scenario import ScenarioError, load_scenario
    from drake_dock.evaluation.episode import prepare_scenario
    from drake_dock.evaluation.timing import machine_baseline
    from drake_dock.perception.features import project_fiducials
    from drake_dock.sim.rendering import RgbdRenderer
    from drake_dock.sim.world import episode_world

    try:
        scenario, _ = prepare_scenario(load_scenario(args.scenario))
        distances = [float(v) for v in args.distances.split(",")]
    except (ScenarioError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    renderer = RgbdRenderer(scenario, world=episode_world(scenario))
    camera = renderer.camera  # the true camera the images are drawn with
    K = scenario.camera.intrinsics()
    station = scenario.station_pose
    X_WS = station.pose_W()
    heading = np.radians(station.yaw_deg)
    # A 48x48 window at the principal point.
    centre = (camera.cx - 24, camera.cy - 24, camera.cx + 24, camera.cy + 24)
    print(f"machine baseline: {machine_baseline()}")
    print(f"{scenario.camera.width}x{scenario.camera.height}, renderer {scenario.camera.renderer}")
    for distance in distances:
        x = station.x + distance * np.cos(heading)
        y = station.y + distance * np.sin(heading)
        pose = (x, y, heading)

        def at(i, pose=pose):
            return (pose[0] + 1e-6 * i, pose[1], pose[2])

        colour = _median_ms(lambda i: renderer.color_rgba(*at(i)), args.repeats)
        depth = _median_ms(lambda i: renderer.depth(*at(i)), args.repeats)
        small = _median_ms(lambda i: renderer.color_rgba_window(*at(i), centre), args.repeats)
        s_px, Z = project_fiducials(np.array(pose), X_WS, K)
        # A window of three fiducial radii (~4 cm disks) around each.
        half = [max(8.0, 3.0 * 0.02 * K[0, 0] / z) for z in Z]
        windows = [(u - h, v - h, u + h, v + h) for (u, v), h in zip(s_px, half)]
        # The windows as the renderer grows them (to blocks, holding the principal point).
        grown = [renderer.color_rgba_window(*pose, window)[1] for window in windows]
        drawn = sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in grown)

        def four(i, windows=windows):
            for window in windows:
                renderer.color_rgba_window(*at(i), window)

        per_fiducial = _median_ms(four, args.repeats)
        print(
            f"{distance:4.2f} m: colour {colour:5.1f} ms, depth {depth:4.1f} ms, 48x48 window"
            f" {small:4.1f} ms, four fiducial windows {per_fiducial:5.1f} ms"
            f" ({drawn / (camera.width * camera.height):.0%} of the pixels drawn)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
