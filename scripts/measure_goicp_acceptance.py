"""Measure how well the model fits the cloud under GO-ICP registrations that pass verification
(5.1)-(5.2), right ones and wrong ones, to choose the fit thresholds of ``VerificationConfig``
(``min_fitness``, ``max_inlier_rmse_m``, ``min_extent_fraction``, ``min_point_fraction``;
README: GO-ICP acceptance), and the registered station's height and tilt off the floor
(``floor_margin_m``, ``floor_tilt_deg``: GO-ICP's pose before it is stood on the floor; in the
CSV, with these checks off too).

Every cloud goes through ``estimate_initial_pose`` as the robot runs it (its attempts, retries
after flips), with the fit thresholds off: the registration it returns is the one verification
alone accepts, with its fit measures (``pose_verification.check_fit``). Clouds:

* generated (:mod:`drake_dock.perception.synthetic_views`, truth known): whole views of the
  station at 1.5-2 m, the same with 10 % clutter, slivers of them (the outer 15-35 % across the
  line of sight, as an image border leaves them); views of other station-sized objects
  (``box_cone``, ``box_bars``) and of no object (a wall patch, a corner, a pole, clutter);
* rendered: frames of the scenario's lab as its simulated camera draws them (the true camera,
  the station as built, the scenario's depth model: ``episode_world``, ``depth_noise_model``),
  preprocessed as the robot does (nominal camera), from robot poses at each distance and
  bearing from the station, yawed by each offset from facing it: 0 puts the station in the
  image centre, about +-31 deg at the image border (the half field of view is 32.6 deg),
  beyond that out of view; the truth is the scenario's station pose (poses behind the lab's
  walls are skipped).

Classes: ``right`` within 2 cm and 3 deg of the truth (what GICP refines; bench_goicp.py's
criterion), ``near`` within 5 cm and 10 deg (GICP may still refine it; reported, not counted
for or against a threshold), ``wrong`` beyond, ``none`` a cloud of no station (every
registration of it is wrong; a rendered cloud is ``none`` when fewer than half its points lie
within 3 cm of the true station). The confusion applies the thresholds to each registration
(a rejected one would be retried on a fresh subsample in the robot).

Writes OUT/acceptance.csv (one row per cloud), OUT/acceptance.md (the tables, also printed) and
OUT/acceptance.png (histograms); ``--report CSV`` prints the tables of an earlier run, with
``--set key=value`` thresholds to try. The default run takes about 10 minutes, niced:

    nice -n 19 python scripts/measure_goicp_acceptance.py --out /tmp/acceptance

(Lists that start with a minus sign need the = form: ``--bearings=-50,0,50``.)
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from drake_dock.config.perception import VerificationConfig
from drake_dock.config.scenario import load_scenario
from drake_dock.evaluation.pose_experiment import PosePipeline, pose_errors, robot_pose_W
from drake_dock.perception import synthetic_views as sv
from drake_dock.perception.pose_verification import (
    fit_failures,
    tilt_from_up_deg,
    turned_upright,
)
from drake_dock.sim.rendering import RgbdRenderer
from drake_dock.sim.stereo_depth import depth_noise_model
from drake_dock.sim.world import episode_world
from drake_dock.util.paths import DIAGRAMS_DIR

RIGHT_M, RIGHT_DEG = 0.02, 3.0
NEAR_M, NEAR_DEG = 0.05, 10.0
# A rendered cloud holds the station when at least this fraction of its points lies within
# STATION_POINT_M of the true station [-], [m].
STATION_FRACTION, STATION_POINT_M = 0.5, 0.03
# The lab's walls (models/lab.sdf: inner faces of the back wall, x = -1.2 m, and of the side
# wall, y = 2.5 m) less the robot's hull radius: robot poses beyond are skipped [m].
LAB_X_MIN_M, LAB_Y_MAX_M = -1.2 + 0.15, 2.5 - 0.15
CLASSES = ("right", "near", "wrong", "none")
MEASURES = (("fitness", "fitness [-]", 1.0), ("inlier_rmse_m", "inlier RMSE [mm]", 1e3))
MEASURES += (("extent_fraction", "extent [-]", 1.0), ("point_fraction", "point fraction [-]", 1.0))
FIELDS = [
    "source",
    "kind",
    "label",
    "points",
    "registered",
    "class",
    "position_m",
    "attitude_deg",
    "fitness",
    "inlier_rmse_m",
    "extent_fraction",
    "point_fraction",
    "inlier_distance_m",
    "height_m",
    "tilt_deg",
    "attempts",
    "rejected_flips",
    "estimated_runtime_s",
    "note",
]


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default=str(DIAGRAMS_DIR / "sim.yaml"))
    parser.add_argument("--seeds", default="0:6", help="start:stop of the station view seeds")
    parser.add_argument(
        "--other-seeds", default="0:1", help="start:stop of the seeds of the other objects"
    )
    parser.add_argument("--distances", default="1.2,2.0,2.8,3.5", help="rendered, [m]")
    parser.add_argument("--bearings", default="-50,0,50", help="rendered, from the face [deg]")
    parser.add_argument("--offsets", default="0,31,-31,34,-34,60,180", help="rendered, [deg]")
    parser.add_argument("--no-rendered", action="store_true", help="generated clouds only")
    parser.add_argument("--out", default="acceptance", help="output directory")
    parser.add_argument("--report", help="print the tables of this acceptance.csv")
    parser.add_argument("--set", nargs="*", default=[], help="VerificationConfig key=value")
    return parser.parse_args(argv)


def _range(text: str) -> range:
    start, stop = (int(x) for x in text.split(":"))
    return range(start, stop)


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x]


# --- Registration and judging ------------------------------------------------------------------


def judge(position_m: float, attitude_deg: float) -> str:
    if position_m <= RIGHT_M and attitude_deg <= RIGHT_DEG:
        return "right"
    if position_m <= NEAR_M and attitude_deg <= NEAR_DEG:
        return "near"
    return "wrong"


def register(pipeline: PosePipeline, points_W, X_WO, seed: int, sampling=None) -> dict:
    """``estimate_initial_pose`` with the fit thresholds off (the pipeline's config)."""
    init = pipeline.initialize(_Cloud(points_W, X_WO, sampling), seed=seed)
    row = {
        "points": len(points_W),
        "registered": init.X_WS is not None,
        "attempts": init.attempts,
        "rejected_flips": init.rejected_flips,
        "estimated_runtime_s": init.estimated_runtime_s,
        "note": init.note,
        "X_WS": init.X_WS,
    }
    if init.X_WS is not None:
        row.update(
            fitness=init.fit.fitness,
            inlier_rmse_m=init.fit.inlier_rmse_m,
            extent_fraction=init.fit.extent_fraction,
            point_fraction=init.fit.point_fraction,
            inlier_distance_m=init.fit.inlier_distance_m,
        )
    if init.X_WS is not None and init.goicp is not None:
        # GO-ICP's own pose, before it is stood on the floor (planar prior): its tilt, and the
        # height of its origin turned upright about the cloud's centroid.
        polished = np.linalg.inv(init.goicp.transform)
        upright = turned_upright(polished, np.asarray(points_W, dtype=float).mean(axis=0))
        row.update(height_m=float(upright[2, 3]), tilt_deg=tilt_from_up_deg(polished))
    return row


@dataclasses.dataclass
class _Cloud:
    """What ``PosePipeline.initialize`` reads of a StationCloud."""

    points_W: np.ndarray
    X_WO: np.ndarray
    sampling: object = None


def generated_rows(pipeline: PosePipeline, seeds: range, other_seeds: range):
    shapes = sv.station_shapes(pipeline.config.goicp_model_spacing_m)
    station = shapes["station"]
    clutter = sv.ViewSettings(outlier_fraction=0.1)
    for seed in seeds:
        whole = sv.make_view(station, seed)
        views = [
            ("station", whole),
            ("station_clutter", sv.make_view(station, seed, clutter)),
            ("station_sliver", sv.sliver(whole, 0.15 + 0.04 * (seed % 6), (-1) ** seed)),
        ]
        for kind, view in views:
            row = register(pipeline, view.points_W, view.X_WO, seed)
            if row["registered"]:
                X_SW = np.linalg.inv(row["X_WS"])
                attitude, position = sv.pose_error(X_SW, view, station)
                row.update(
                    position_m=position,
                    attitude_deg=attitude,
                    **{"class": judge(position, attitude)},
                )
            yield {"source": "generated", "kind": kind, "label": f"{kind}/{seed}", **row}
    for seed in other_seeds:
        views = [(name, sv.make_view(shapes[name], seed)) for name in ("box_cone", "box_bars")]
        views += [(kind, sv.non_station_view(kind, seed)) for kind in sv.NON_STATION_KINDS]
        for kind, view in views:
            row = register(pipeline, view.points_W, view.X_WO, seed)
            if row["registered"]:
                row["class"] = "none"
            yield {"source": "generated", "kind": kind, "label": f"{kind}/{seed}", **row}


def rendered_rows(scenario, pipeline: PosePipeline, distances, bearings, offsets):
    renderer = RgbdRenderer(scenario, world=episode_world(scenario))
    depth_noise = depth_noise_model(renderer.camera, scenario.noise)
    X_WS_true = scenario.station_pose.pose_W().GetAsMatrix4()
    truth_tree = cKDTree(pipeline.model)
    X_SW_true = np.linalg.inv(X_WS_true)
    index = 0
    for distance in distances:
        for bearing in bearings:
            for offset in offsets:
                index += 1
                b = math.radians(bearing)
                pose = robot_pose_W(
                    scenario, distance * math.cos(b), distance * math.sin(b), bearing + offset
                )
                if pose[0] < LAB_X_MIN_M or pose[1] > LAB_Y_MAX_M:
                    continue
                frame = renderer.render(*pose)
                X_WO = frame.X_WO.GetAsMatrix4()
                rng = np.random.default_rng([scenario.seed, index])
                cloud = pipeline.preprocess(depth_noise(frame.depth, rng), X_WO)
                label = f"d={distance:g} b={bearing:g} o={offset:g}"
                row = {"source": "rendered", "kind": "rendered", "label": label}
                if not cloud.valid:
                    yield {**row, "points": 0, "registered": False, "note": cloud.reason}
                    continue
                row.update(register(pipeline, cloud.points_W, X_WO, index, cloud.sampling))
                if row["registered"]:
                    on_station, _ = truth_tree.query(
                        cloud.points_W @ X_SW_true[:3, :3].T + X_SW_true[:3, 3]
                    )
                    position, attitude = pose_errors(row["X_WS"], X_WS_true)
                    row.update(position_m=position, attitude_deg=attitude)
                    held = np.mean(on_station <= STATION_POINT_M) >= STATION_FRACTION
                    row["class"] = judge(position, attitude) if held else "none"
                yield row


# --- Tables and histograms ---------------------------------------------------------------------


def _registered(rows: list[dict]) -> list[dict]:
    return [r for r in rows if r.get("registered") in (True, "True")]


def _value(row: dict, key: str) -> float:
    """A measure of a row read back from the CSV (NaN where there is none: no station)."""
    return float(row[key]) if row.get(key) not in (None, "") else math.nan


def failures(row: dict, config: VerificationConfig) -> list[str]:
    """The fit thresholds a row's measures fail (``pose_verification.fit_failures``)."""
    fitness, rmse, extent, points = (_value(row, key) for key, _, _ in MEASURES)
    return fit_failures(fitness, rmse, extent, config, _value(row, "inlier_distance_m"), points)


def accepted(row: dict, config: VerificationConfig) -> bool:
    return not failures(row, config)


def distribution_table(rows: list[dict]) -> list[str]:
    """Per class: registrations, and min / p5 / median / p95 / max of each measure."""
    head = "| class | registrations |"
    head += "".join(f" {label} min / p5 / p50 / p95 / max |" for _, label, _ in MEASURES)
    lines = [head, "|---|---|" + "---|" * len(MEASURES)]
    registered = _registered(rows)
    for name in CLASSES:
        sub = [r for r in registered if r["class"] == name]
        cells = []
        for key, _, scale in MEASURES:
            values = np.array([_value(r, key) * scale for r in sub])
            values = values[np.isfinite(values)]  # no point fraction without an image
            if len(values) == 0:
                cells.append("-")
                continue
            q = np.percentile(values, [0, 5, 50, 95, 100])
            cells.append(" / ".join(f"{v:.3g}" for v in q))
        lines.append(f"| {name} | {len(sub)} | " + " | ".join(cells) + " |")
    return lines


def confusion_table(rows: list[dict], config: VerificationConfig) -> list[str]:
    """Per class: registrations accepted and rejected by the fit thresholds, and by which."""
    lines = [
        "| class | registrations | accepted | rejected | fitness | RMSE | extent | points |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in CLASSES:
        sub = [r for r in _registered(rows) if r["class"] == name]
        failing = [failures(r, config) for r in sub]
        counts = [
            sum(any(f.startswith(word) for f in fails) for fails in failing)
            for word in ("fitness", "inlier RMSE", "extent", "point fraction")
        ]
        ok = sum(not fails for fails in failing)
        lines.append(
            f"| {name} | {len(sub)} | {ok} | {len(sub) - ok} | "
            + " | ".join(map(str, counts))
            + " |"
        )
    return lines


def kind_table(rows: list[dict], config: VerificationConfig) -> list[str]:
    """Per kind of cloud: clouds, preprocessed to nothing, no registration passing
    verification, each class, and accepted at the thresholds."""
    lines = [
        "| kind | clouds | no cloud | not verified | right | near | wrong | none | accepted |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for kind in dict.fromkeys(r["kind"] for r in rows):
        sub = [r for r in rows if r["kind"] == kind]
        registered = _registered(sub)
        no_cloud = sum(int(r["points"]) == 0 for r in sub)
        classes = [sum(r["class"] == c for r in registered) for c in CLASSES]
        ok = [r["class"] for r in registered if accepted(r, config)]
        summary = ", ".join(f"{ok.count(c)} {c}" for c in CLASSES if ok.count(c)) or "-"
        lines.append(
            f"| {kind} | {len(sub)} | {no_cloud} | {len(sub) - no_cloud - len(registered)} | "
            + " | ".join(map(str, classes))
            + f" | {summary} |"
        )
    return lines


def report(rows: list[dict], config: VerificationConfig) -> str:
    thresholds = (
        f"min_fitness {config.min_fitness:g} (inliers within {config.inlier_distance_m:g} m), "
        f"max_inlier_rmse_m {config.max_inlier_rmse_m:g}, "
        f"min_extent_fraction {config.min_extent_fraction:g}, "
        f"min_point_fraction {config.min_point_fraction:g}"
    )
    wrong = [
        f"| {r['kind']} | {r['label']} | {r['class']} | {int(r['points'])} | "
        f"{_value(r, 'position_m'):.3f} | {_value(r, 'attitude_deg'):.1f} | "
        f"{_value(r, 'fitness'):.3f} | {1e3 * _value(r, 'inlier_rmse_m'):.1f} | "
        f"{_value(r, 'extent_fraction'):.2f} | {_value(r, 'point_fraction'):.2f} | "
        f"{'ACCEPTED' if accepted(r, config) else 'rejected'} |"
        for r in _registered(rows)
        if r["class"] in ("wrong", "none")
    ]
    parts = [
        "Fit of the registrations that pass verification (5.1)-(5.2)",
        "",
        *distribution_table(rows),
        "",
        f"At the thresholds: {thresholds}",
        "",
        *confusion_table(rows, config),
        "",
        "Per kind of cloud (registrations passing verification by class; accepted at the "
        "thresholds):",
        "",
        *kind_table(rows, config),
        "",
        "Wrong registrations and registrations of no station:",
        "",
        "| kind | cloud | class | points | pos. err. [m] | att. err. [deg] | fitness | "
        "RMSE [mm] | extent | points | at the thresholds |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
        *wrong,
    ]
    return "\n".join(parts) + "\n"


def plot(path: Path, rows: list[dict], config: VerificationConfig) -> None:
    # matplotlib on first use: its import (~0.3 s) is paid only where plots are drawn.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"right": "tab:green", "near": "tab:olive", "wrong": "tab:red", "none": "tab:purple"}
    limits = {
        "fitness": config.min_fitness,
        "inlier_rmse_m": 1e3 * config.max_inlier_rmse_m,
        "extent_fraction": config.min_extent_fraction,
        "point_fraction": config.min_point_fraction,
    }
    registered = _registered(rows)
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    for ax, (key, label, scale) in zip(axes.ravel(), MEASURES):
        values = [[_value(r, key) * scale for r in registered if r["class"] == c] for c in CLASSES]
        values = [[x for x in v if math.isfinite(x)] for v in values]
        everything = np.concatenate([v for v in values if v] or [[0.0, 1.0]])
        bins = np.linspace(everything.min(), everything.max(), 30)
        ax.hist(values, bins=bins, stacked=True, color=[colours[c] for c in CLASSES], label=CLASSES)
        ax.axvline(limits[key], color="k", linestyle="--", label="threshold")
        ax.set_xlabel(label)
        ax.set_ylabel("registrations")
        ax.set_yscale("log")
    axes[1, 2].axis("off")
    ax = axes[1, 1]
    for c in CLASSES:
        sub = [r for r in registered if r["class"] == c]
        ax.scatter(
            [_value(r, "extent_fraction") for r in sub],
            [_value(r, "fitness") for r in sub],
            s=14,
            color=colours[c],
            label=c,
        )
    ax.axvline(config.min_extent_fraction, color="k", linestyle="--")
    ax.axhline(config.min_fitness, color="k", linestyle="--")
    ax.set_xlabel("extent [-]")
    ax.set_ylabel("fitness [-]")
    ax.legend()
    axes[0, 0].legend()
    fig.suptitle("GO-ICP registrations passing verification: fit by class (dashed: thresholds)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _config(overrides: list[str]) -> VerificationConfig:
    values = {k: float(v) for k, v in (item.split("=", 1) for item in overrides)}
    return dataclasses.replace(VerificationConfig(), **values)


def main(argv=None) -> int:
    args = parse_args(argv)
    config = _config(args.set)
    if args.report:
        with open(args.report, newline="") as f:
            print(report(list(csv.DictReader(f)), config), end="")
        return 0
    scenario = load_scenario(args.scenario)
    scenario.perception.verification = dataclasses.replace(
        scenario.perception.verification,
        min_fitness=0.0,
        max_inlier_rmse_m=math.inf,
        min_extent_fraction=0.0,
        min_point_fraction=0.0,
        floor_margin_m=math.inf,
        floor_tilt_deg=math.inf,
    )
    pipeline = PosePipeline(scenario)
    sources = [generated_rows(pipeline, _range(args.seeds), _range(args.other_seeds))]
    if not args.no_rendered:
        sources.append(
            rendered_rows(
                scenario,
                pipeline,
                _floats(args.distances),
                _floats(args.bearings),
                _floats(args.offsets),
            )
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    start = time.perf_counter()
    for source in sources:
        for row in source:
            row.pop("X_WS", None)
            rows.append(row)
            measures = (
                f"fitness {row['fitness']:.2f}, RMSE {1e3 * row['inlier_rmse_m']:.1f} mm, "
                f"extent {row['extent_fraction']:.2f}: {row['class']}"
                if row["registered"]
                else row["note"][:80]
            )
            print(
                f"[{time.perf_counter() - start:6.0f} s] {row['label']}: {row['points']} points, "
                f"{measures}",
                file=sys.stderr,
                flush=True,
            )
    with open(out / "acceptance.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS, restval="")
        writer.writeheader()
        writer.writerows(rows)
    with open(out / "acceptance.csv", newline="") as f:
        rows = list(csv.DictReader(f))  # as --report reads them
    text = report(rows, config)
    (out / "acceptance.md").write_text(text)
    plot(out / "acceptance.png", rows, config)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
