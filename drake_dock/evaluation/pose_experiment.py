"""The thesis's pose-estimation experiment (Table 6.1) in simulation, and the perception stage
timings of ``drake-dock bench``.

Three robot poses with the station in view at about 1.6, 2.1 and 2.1 m; at each, ``trials``
trials with fresh sensor noise: frames as the scenario's camera takes them (:class:`WorldCamera`:
the episode world's true camera and station as built, the camera's depth error model, stereo in
diagrams/sim.yaml). Each trial: preprocess the depth image, GO-ICP with
verification (the initial pose), then ten GICP tracking updates on fresh frames from that pose,
filtered as the tracker filters them (the refined pose). Errors are against the true station
pose: position = Euclidean distance of the station origin, attitude = geodesic angle (2.4.6).
:func:`write_outputs` writes ``pose_table.csv`` / ``pose_table.md`` (one row per pose, Table 6.1's
columns; the Markdown file also holds the thesis's SITL rows), ``pose_trials.csv`` (one row per
trial) and ``pose_table.png``.

A trial succeeds when GO-ICP returned a verified pose and the refined pose is within
``SUCCESS_POSITION_M`` and ``SUCCESS_ATTITUDE_DEG`` of the truth.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from drake_dock.config.scenario import perception_config
from drake_dock.perception import goicp
from drake_dock.perception.distance_transform import cached_distance_transform
from drake_dock.perception.gicp import refine, station_gicp_model, station_registration_cloud
from drake_dock.perception.goicp import warm_up
from drake_dock.perception.pose_verification import estimate_initial_pose
from drake_dock.perception.preprocess import preprocess_depth
from drake_dock.sim.rendering import RenderedFrame, RgbdRenderer
from drake_dock.sim.stereo_depth import depth_noise_model
from drake_dock.sim.world import episode_world
from drake_dock.systems.gicp_tracker import blend_poses, smoothing_weight

# Robot poses in the station frame S: x [m] out of the docking face, y [m], yaw [deg] relative to
# the station's (0 = facing away from it, camera looking at it). Distances 1.6, 2.13, 2.13 m.
POSES_S = [(1.6, 0.0, 0.0), (2.1, 0.35, 8.0), (2.1, -0.35, -8.0)]
SUCCESS_POSITION_M = 0.02
SUCCESS_ATTITUDE_DEG = 2.0
# GICP tracking updates (fresh frames, 0.1 s apart, 1 s in all) after the initialisation, each
# filtered as the tracker does (GicpConfig.smoothing_time_constant_s).
GICP_UPDATES = 10
TRACKING_PERIOD_S = 0.1
# Thesis Table 6.1 (SITL): GO-ICP pos [m], att [deg], GICP pos, att, success [%], distance [m],
# normalised error [%], GO-ICP runtime [s].
THESIS_TABLE_6_1 = [
    (0.045, 0.534, 0.048, 0.292, 100, 2.08, 2, 3.51),
    (0.051, 0.618, 0.053, 0.890, 100, 1.58, 3, 5.13),
    (0.061, 0.954, 0.050, 0.879, 80, 2.10, 2, 3.02),
]
COLUMNS = [
    "pose",
    "goicp_position_error_m",
    "goicp_attitude_error_deg",
    "gicp_position_error_m",
    "gicp_attitude_error_deg",
    "success_rate_pct",
    "distance_m",
    "normalized_error_pct",
    "goicp_runtime_s",
    "trials",
    "rejected_flips",
]


def robot_poses_W(scenario) -> list[tuple[float, float, float]]:
    """(x, y, yaw [rad]) in the map of the three evaluation poses."""
    return [robot_pose_W(scenario, x, y, yaw) for x, y, yaw in POSES_S]


def robot_pose_W(scenario, x_S: float, y_S: float, yaw_S_deg: float) -> tuple[float, float, float]:
    """(x, y, yaw [rad]) in the map of a robot pose given in the station frame."""
    st = scenario.station_pose
    c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
    return (
        st.x + c * x_S - s * y_S,
        st.y + s * x_S + c * y_S,
        st.yaw_rad + math.radians(yaw_S_deg),
    )


def pose_errors(X_WS_est: np.ndarray, X_WS_true: np.ndarray) -> tuple[float, float]:
    """(position error [m], geodesic attitude error [deg])."""
    dp = float(np.linalg.norm(X_WS_est[:3, 3] - X_WS_true[:3, 3]))
    R = X_WS_true[:3, :3].T @ X_WS_est[:3, :3]
    angle = math.degrees(math.acos(min(1.0, max(-1.0, (np.trace(R) - 1.0) / 2.0))))
    return dp, angle


class PosePipeline:
    """Preprocessing, GO-ICP initialisation and GICP refinement, prepared once per scenario."""

    def __init__(self, scenario):

        self.scenario = scenario
        self.config = perception_config(scenario)
        self.K = scenario.camera.intrinsics()
        self.model = station_registration_cloud(self.config.goicp_model_spacing_m)[0]
        g = self.config.goicp
        self.dt = cached_distance_transform(self.model, g.dt_grid_size, g.dt_extent_factor)

        warm_up()
        self._gicp_model_key = (
            self.config.gicp.model_spacing_m,
            self.config.gicp.covariance_neighbours,
        )
        self.gicp_model = station_gicp_model(*self._gicp_model_key)

    def preprocess(self, depth, X_WO, seed=0):

        return preprocess_depth(depth, self.K, X_WO, self.config.preprocess, seed=seed)

    def initialize(self, cloud, seed=0):

        goicp = dataclasses.replace(self.config.goicp, seed=self.config.goicp.seed + seed)
        return estimate_initial_pose(
            cloud.points_W,
            cloud.X_WO,
            self.model,
            goicp,
            self.config.verification,
            self.dt,
            getattr(cloud, "sampling", None),
        )

    def refine(self, cloud, X_WS, tracking=False):
        """GICP from X_WS; ``tracking``: X_WS is the previous GICP result (gicp.refine)."""

        g = self.config.gicp
        if (g.model_spacing_m, g.covariance_neighbours) != self._gicp_model_key:
            # A changed configuration (a measurement's variant) gets its own model.
            self._gicp_model_key = (g.model_spacing_m, g.covariance_neighbours)
            self.gicp_model = station_gicp_model(*self._gicp_model_key)
        result = refine(
            cloud.tracking_points_W,
            self.gicp_model,
            np.linalg.inv(X_WS),
            self.config.gicp,
            view=(cloud.X_WO, self.K),
            tracking=tracking,
        )
        return np.linalg.inv(result.X_SW), result


class WorldCamera:
    """Frames of ``scenario``'s episode world as its camera takes them: drawn with the world's
    true camera and the station as built (:func:`~drake_dock.sim.world.episode_world`, the
    ranges' midpoints as in ``drake-dock dock``), depth errors from the camera's model
    (:func:`~drake_dock.sim.stereo_depth.depth_noise_model`: stereo in diagrams/sim.yaml,
    Gaussian in ideal.yaml). Frames carry the nominal camera pose and intrinsics, as perception
    assumes them."""

    def __init__(self, scenario):
        self.renderer = RgbdRenderer(scenario, world=episode_world(scenario))
        self._noise = depth_noise_model(self.renderer.camera, scenario.noise)

    def frame(self, robot_pose) -> RenderedFrame:
        """The noise-free frame from robot pose (x, y, yaw)."""
        return self.renderer.render(*(float(v) for v in robot_pose))

    def noisy_depth(self, frame: RenderedFrame, rng: np.random.Generator) -> np.ndarray:
        """``frame``'s depth image with fresh depth errors drawn from ``rng``."""
        return self._noise(frame.depth, rng)


def evaluate_pose(scenario, trials: int = 5, progress: bool = False):
    """Run the experiment; returns (one summary dict per pose, one dict per trial)."""

    pipeline = PosePipeline(scenario)
    camera = WorldCamera(scenario)
    st = scenario.station_pose
    X_WS_true = st.pose_W().GetAsMatrix4()
    rows, records = [], []
    for index, pose in enumerate(robot_poses_W(scenario)):
        frame = camera.frame(pose)
        X_WO = frame.X_WO.GetAsMatrix4()
        distance = math.hypot(pose[0] - st.x, pose[1] - st.y)
        for trial in range(trials):
            rng = np.random.default_rng([scenario.seed, index, trial])
            record = {"pose": index + 1, "trial": trial + 1, "distance_m": distance}
            cloud = pipeline.preprocess(camera.noisy_depth(frame, rng), X_WO)
            init = pipeline.initialize(cloud, seed=trial) if cloud.valid else None
            record["cloud_points"] = len(cloud.points_W)
            record["goicp_runtime_s"] = init.runtime_s if init else math.nan
            record["rejected_flips"] = init.rejected_flips if init else 0
            record["goicp_verified"] = bool(init and init.X_WS is not None)
            nan_errors = dict.fromkeys(
                [
                    "goicp_position_error_m",
                    "goicp_attitude_error_deg",
                    "gicp_position_error_m",
                    "gicp_attitude_error_deg",
                ],
                math.nan,
            )
            record.update(nan_errors)
            if record["goicp_verified"]:
                p, a = pose_errors(init.X_WS, X_WS_true)
                record["goicp_position_error_m"], record["goicp_attitude_error_deg"] = p, a
                X_WS = init.X_WS
                gicp_times = []
                tau = pipeline.config.gicp.smoothing_time_constant_s
                for k in range(GICP_UPDATES):
                    update = pipeline.preprocess(camera.noisy_depth(frame, rng), X_WO)
                    if update.valid:
                        X_new, result = pipeline.refine(update, X_WS, tracking=k > 0)
                        gicp_times.append(result.runtime_s)
                        alpha = 1.0 if k == 0 else smoothing_weight(TRACKING_PERIOD_S, tau)
                        X_WS = blend_poses(X_WS, X_new, alpha)
                record["gicp_time_s"] = float(np.mean(gicp_times)) if gicp_times else math.nan
                p, a = pose_errors(X_WS, X_WS_true)
                record["gicp_position_error_m"], record["gicp_attitude_error_deg"] = p, a
            record["success"] = bool(
                record["goicp_verified"]
                and record["gicp_position_error_m"] <= SUCCESS_POSITION_M
                and record["gicp_attitude_error_deg"] <= SUCCESS_ATTITUDE_DEG
            )
            records.append(record)
            if progress:
                print(
                    f"pose {index + 1} trial {trial + 1}: GO-ICP "
                    f"{record['goicp_position_error_m']:.4f} m / "
                    f"{record['goicp_attitude_error_deg']:.2f} deg in "
                    f"{record['goicp_runtime_s']:.2f} s; GICP "
                    f"{record['gicp_position_error_m']:.4f} m / "
                    f"{record['gicp_attitude_error_deg']:.3f} deg",
                    flush=True,
                )
        rows.append(_summarise(index + 1, [r for r in records if r["pose"] == index + 1]))
    return rows, records


def _summarise(pose: int, trials: list[dict]) -> dict:
    def mean(key):
        values = [t[key] for t in trials if not math.isnan(t[key])]
        return float(np.mean(values)) if values else math.nan

    distance = trials[0]["distance_m"]
    gicp_position = mean("gicp_position_error_m")
    return {
        "pose": pose,
        "goicp_position_error_m": mean("goicp_position_error_m"),
        "goicp_attitude_error_deg": mean("goicp_attitude_error_deg"),
        "gicp_position_error_m": gicp_position,
        "gicp_attitude_error_deg": mean("gicp_attitude_error_deg"),
        "success_rate_pct": 100.0 * sum(t["success"] for t in trials) / len(trials),
        "distance_m": distance,
        "normalized_error_pct": 100.0 * gicp_position / distance,
        "goicp_runtime_s": mean("goicp_runtime_s"),
        "trials": len(trials),
        "rejected_flips": int(sum(t["rejected_flips"] for t in trials)),
    }


def format_markdown(rows: list[dict]) -> str:
    head = (
        "| pose | GO-ICP pos. err. [m] | GO-ICP att. err. [deg] | GICP pos. err. [m] | "
        "GICP att. err. [deg] | success [%] | distance [m] | normalised err. [%] | "
        "GO-ICP runtime [s] |"
    )
    lines = ["Pose estimation in simulation (thesis Table 6.1 layout)", "", head, "|" + "---|" * 9]
    for r in rows:
        lines.append(
            f"| {r['pose']} | {r['goicp_position_error_m']:.4f} | "
            f"{r['goicp_attitude_error_deg']:.3f} | {r['gicp_position_error_m']:.4f} | "
            f"{r['gicp_attitude_error_deg']:.3f} | {r['success_rate_pct']:.0f} | "
            f"{r['distance_m']:.2f} | {r['normalized_error_pct']:.2f} | "
            f"{r['goicp_runtime_s']:.3f} |"
        )
    lines += ["", "Thesis Table 6.1 (SITL, Gazebo):", "", head, "|" + "---|" * 9]
    for i, t in enumerate(THESIS_TABLE_6_1, start=1):
        lines.append(f"| {i} | " + " | ".join(str(v) for v in t) + " |")
    return "\n".join(lines) + "\n"


def write_outputs(out: Path, rows: list[dict], trials: list[dict]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "pose_table.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    keys = list(trials[0].keys()) if trials else []
    for t in trials:
        keys += [k for k in t if k not in keys]
    with open(out / "pose_trials.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys, restval="")
        writer.writeheader()
        writer.writerows(trials)
    (out / "pose_table.md").write_text(format_markdown(rows))
    _plot(out / "pose_table.png", rows, trials)


def _plot(path: Path, rows: list[dict], trials: list[dict]) -> None:
    # matplotlib on first use: its import (~0.3 s) is paid only where plots are drawn.
    import matplotlib

    matplotlib.use("Agg")
    # matplotlib on first use: its import (~0.3 s) is paid only where plots are drawn.
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    poses = [r["pose"] for r in rows]
    labels = [f"pose {r['pose']}\n{r['distance_m']:.2f} m" for r in rows]
    for ax, key, unit, scale in (
        (axes[0], "position_error_m", "position error [mm]", 1000.0),
        (axes[1], "attitude_error_deg", "attitude error [deg]", 1.0),
    ):
        for offset, stage, colour in ((-0.18, "goicp", "tab:orange"), (0.18, "gicp", "tab:blue")):
            for pose in poses:
                values = [scale * t[f"{stage}_{key}"] for t in trials if t["pose"] == pose]
                ax.scatter(np.full(len(values), pose + offset), values, s=12, color=colour)
            means = [scale * r[f"{stage}_{key}"] for r in rows]
            ax.bar(
                np.array(poses) + offset,
                means,
                width=0.32,
                alpha=0.4,
                color=colour,
                label="GO-ICP" if stage == "goicp" else "GICP",
            )
        ax.set_xticks(poses, labels)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle("Station pose errors (bars: means; dots: trials)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def perception_stage_timings(scenario, repeats: int = 10, seed: int = 0) -> dict:
    """Wall-clock seconds of each perception stage on the default view (for benchmarks).

    Returns {name: [seconds, ...]} for ``preprocess`` (per 640x480 frame; ``preprocess_near``
    0.6 m from the station), ``goicp`` (full SO(3)), ``goicp_planar``, ``gicp`` (one update of
    a tracking sequence from a still robot, small_gicp), ``gicp_open3d`` and ``gicp_moving``
    (small_gicp while the robot approaches).
    Frames as the scenario's camera takes them (:class:`WorldCamera`: stereo depth in
    diagrams/sim.yaml). GO-ICP gets each cloud moved by a random yaw in [-180, 180] deg and a
    1 m translation, so that the identity (where its first ICP starts) is no hint, and the camera
    pose moved with it (its optimality gap knows the depth noise, as in the loop);
    ``goicp_failures`` counts results in a wrong basin, more than 10 cm / 15 deg from the truth
    (before verification, which rejects flips and retries); a few degrees off is normal, GICP
    refines it.
    """

    pipeline = PosePipeline(scenario)
    camera = WorldCamera(scenario)
    pose = robot_poses_W(scenario)[1]
    frame = camera.frame(pose)
    X_WO = frame.X_WO.GetAsMatrix4()
    rng = np.random.default_rng(seed)
    depths = [camera.noisy_depth(frame, rng) for _ in range(repeats)]
    times = {k: [] for k in ("preprocess", "goicp", "goicp_planar", "gicp", "gicp_open3d")}
    clouds = []
    pipeline.preprocess(depths[0], X_WO)  # warm-up
    for depth in depths:
        start = time.perf_counter()
        clouds.append(pipeline.preprocess(depth, X_WO))
        times["preprocess"].append(time.perf_counter() - start)
    # The same 0.6 m from the station, where it fills most of the image (the docking approach).
    st = scenario.station_pose
    near = camera.frame(robot_pose_W(scenario, 0.6, 0.0, 0.0))
    X_WO_near = near.X_WO.GetAsMatrix4()
    times["preprocess_near"] = []
    for _ in range(repeats):
        noisy = camera.noisy_depth(near, rng)
        start = time.perf_counter()
        pipeline.preprocess(noisy, X_WO_near)
        times["preprocess_near"].append(time.perf_counter() - start)

    X_WS = st.pose_W().GetAsMatrix4()
    X_SW = np.linalg.inv(X_WS)
    g = pipeline.config.goicp
    goicp.register(
        clouds[0].points_W, pipeline.model, g, distance_transform=pipeline.dt, camera_pose=X_WO
    )
    times["goicp_failures"] = []
    times["goicp_planar_failures"] = []
    for i, cloud in enumerate(clouds):
        yaw = rng.uniform(-np.pi, np.pi)
        X_AW = np.eye(4)
        X_AW[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        X_AW[:2, 3] = rng.uniform(-1.0, 1.0, 2)
        data = cloud.points_W @ X_AW[:3, :3].T + X_AW[:3, 3]
        for key, planar in (("goicp", False), ("goicp_planar", True)):
            params = dataclasses.replace(g, planar_prior=planar, seed=i)
            result = goicp.register(
                data,
                pipeline.model,
                params,
                distance_transform=pipeline.dt,
                camera_pose=X_AW @ X_WO,
            )
            times[key].append(result.runtime_s)
            position, angle = pose_errors(np.linalg.inv(result.transform), X_AW @ X_WS)
            times[f"{key}_failures"].append(float(position > 0.10 or angle > 15.0))

    for key, backend in (("gicp", "small_gicp"), ("gicp_open3d", "open3d")):
        # A tracking sequence: each update starts from the last estimate (the warm-up 1 cm off),
        # on a fresh noisy frame, as GicpTracker runs it.
        model = station_gicp_model(
            pipeline.config.gicp.model_spacing_m, pipeline.config.gicp.covariance_neighbours
        )
        config = dataclasses.replace(pipeline.config.gicp, backend=backend)
        X = X_SW.copy()
        X[:3, 3] += np.array([0.01, -0.005, 0.005])
        X = refine(clouds[0].tracking_points_W, model, X, config, view=(X_WO, pipeline.K)).X_SW
        for cloud in clouds:
            result = refine(
                cloud.tracking_points_W, model, X, config, view=(X_WO, pipeline.K), tracking=True
            )
            if np.all(np.isfinite(result.X_SW)):
                X = result.X_SW
            times[key].append(result.runtime_s)
    times["gicp_moving"] = _moving_tracking_times(
        scenario, camera, pipeline, pose, X_SW, repeats, rng
    )
    return times


def _moving_tracking_times(
    scenario, camera: WorldCamera, pipeline, pose, X_SW, repeats: int, rng
) -> list[float]:
    """GICP tracking updates while the robot approaches: 1 cm closer and 0.3 deg more yaw per
    0.1 s update (0.1 m/s, 3 deg/s, about the closed loop's hybrid phase), fresh noise each, so
    that the visible model is rebuilt as the viewpoint moves (GicpConfig's reuse fraction)."""

    st = scenario.station_pose
    model = station_gicp_model(
        pipeline.config.gicp.model_spacing_m, pipeline.config.gicp.covariance_neighbours
    )
    toward = np.array([st.x - pose[0], st.y - pose[1]])
    toward /= np.linalg.norm(toward)
    times = []
    for k in range(repeats + 1):
        frame = camera.frame(
            (
                pose[0] + 0.01 * k * toward[0],
                pose[1] + 0.01 * k * toward[1],
                pose[2] + math.radians(0.3 * k),
            ),
        )
        X_WO = frame.X_WO.GetAsMatrix4()
        cloud = pipeline.preprocess(camera.noisy_depth(frame, rng), X_WO)
        result = refine(
            cloud.tracking_points_W, model, X_SW, pipeline.config.gicp, (X_WO, pipeline.K), k > 0
        )
        X_SW = result.X_SW
        if k > 0:
            times.append(result.runtime_s)
    return times
