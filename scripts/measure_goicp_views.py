"""GO-ICP initialisation over the views the robot meets, on rendered frames with the scenario's
depth model (stereo in diagrams/sim.yaml).

A grid of robot poses in front of the station: range (distance of the robot's centre from the
station's origin) times bearing (the direction of the robot from the station, off its +x axis,
as ``randomize.bearing_deg``), the camera looking at the station's origin (full views) or turned
by +-``--partial-offsets`` deg (the station partly out of the image, as while the robot turns in
SEARCH). Views whose robot position is off the lab's free floor (``on_lab_floor`` with the
campaigns' start clearance: the side walls at y = -3 and 2.5 m) are left out, as campaigns
redraw such starts. Each view is rendered
once with the episode world's true camera and built station (:func:`episode_world`, as in
``drake-dock dock``); each seed draws fresh depth noise from the scenario's depth model, then the
frame goes through the scenario's perception as in the loop: preprocessing, GO-ICP with
verification and retries (``estimate_initial_pose``), then GICP from the verified pose (the
first refinement, then ``--gicp-updates`` tracking updates on fresh frames, blended as the
tracker does).

A trial is *correct* when GO-ICP returned a verified pose and either that pose or the GICP
refinement from it is within 2 cm / 2 deg of the true station pose; ``goicp_ok`` says whether
GO-ICP alone was. The estimated runtime is the counted work of all GO-ICP attempts
(``goicp.estimated_runtime_s``, before the scenario's onboard slowdown), the same on any machine.

Prints one table row per (range, bearing) for full views and one for partial views, plus totals,
and writes ``trials.csv``, ``table.md`` and ``summary.json`` to ``--out``. Everything is seeded:
the same arguments give the same table. Default run (6 ranges x 5 bearings, 27 on the floor,
x 4 seeds full, x 2 offsets x 1 seed partial: 162 trials) ~10 min niced on the 2-core machine.

    nice -n 19 python scripts/measure_goicp_views.py --out /tmp/goicp_views
    nice -n 19 python scripts/measure_goicp_views.py --set perception.goicp.trim_fraction=0.2
    python scripts/measure_goicp_views.py --report /tmp/goicp_views/trials.csv
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from drake_dock.config.scenario import load_scenario
from drake_dock.evaluation.episode import START_CLEARANCE_M
from drake_dock.evaluation.pose_experiment import (
    PosePipeline,
    WorldCamera,
    pose_errors,
    robot_pose_W,
)
from drake_dock.sim.models import on_lab_floor
from drake_dock.systems.gicp_tracker import blend_poses, smoothing_weight

POSITION_OK_M = 0.02
ATTITUDE_OK_DEG = 2.0
TRACKING_PERIOD_S = 0.1


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="diagrams/sim.yaml")
    p.add_argument(
        "--ranges", default="1.0,1.5,2.0,2.5,3.0,3.5", help="distances [m], comma-separated"
    )
    p.add_argument("--bearings", default="-50,-25,0,25,50", help="[deg], comma-separated")
    p.add_argument("--seeds", type=int, default=4, help="noise seeds per full view")
    p.add_argument(
        "--partial-offsets", default="28", help="heading offsets [deg] of partial views (+-)"
    )
    p.add_argument("--partial-seeds", type=int, default=1, help="noise seeds per partial view")
    p.add_argument("--gicp-updates", type=int, default=3, help="GICP tracking updates")
    p.add_argument("--seed", type=int, default=0, help="base seed of the noise")
    p.add_argument(
        "--set",
        nargs="*",
        default=[],
        help="scenario overrides key.path=value, e.g. perception.goicp.trim_fraction=0.2",
    )
    p.add_argument("--out", help="directory for trials.csv, table.md, summary.json")
    p.add_argument("--report", help="print the tables of an earlier trials.csv")
    p.add_argument("--quiet", action="store_true", help="no line per trial")
    return p.parse_args(argv)


def overrides_yaml(pairs: list[str]) -> str | None:
    """``a.b.c=v`` pairs -> the YAML flow mapping {a: {b: {c: v}}} (merged)."""
    tree: dict = {}
    for pair in pairs:
        key, value = pair.split("=", 1)
        node = tree
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value

    def flow(node) -> str:
        if isinstance(node, dict):
            return "{" + ", ".join(f"{k}: {flow(v)}" for k, v in node.items()) + "}"
        return str(node)

    return flow(tree) if tree else None


def views(args, scenario) -> list[dict]:
    """The grid on the lab's free floor: full views first, then partial ones."""
    ranges = [float(x) for x in args.ranges.split(",")]
    bearings = [float(x) for x in args.bearings.split(",")]
    offsets = [float(x) for x in args.partial_offsets.split(",") if x.strip()]
    out = []
    for kind, turns, seeds in (
        ("full", [0.0], args.seeds),
        ("partial", [s * o for o in offsets for s in (-1.0, 1.0)], args.partial_seeds),
    ):
        for distance in ranges:
            for bearing in bearings:
                x_S = distance * math.cos(math.radians(bearing))
                y_S = distance * math.sin(math.radians(bearing))
                for offset in turns:
                    # Robot +x away from the station: its camera looks along -x at the station.
                    pose = robot_pose_W(scenario, x_S, y_S, bearing + offset)
                    if not on_lab_floor(pose[0], pose[1], START_CLEARANCE_M):
                        continue
                    out.append(
                        {
                            "kind": kind,
                            "range_m": distance,
                            "bearing_deg": bearing,
                            "offset_deg": offset,
                            "seeds": seeds,
                            "pose": pose,
                        }
                    )
    return out


def measure(args) -> list[dict]:
    scenario = load_scenario(args.scenario, data=overrides_yaml(args.set))
    camera = WorldCamera(scenario)
    pipe = PosePipeline(scenario)
    X_WS_true = scenario.station_pose.pose_W().GetAsMatrix4()
    tau = scenario.perception.gicp.smoothing_time_constant_s
    rows = []
    for index, view in enumerate(views(args, scenario)):
        frame = camera.frame(view["pose"])
        X_WO = frame.X_WO.GetAsMatrix4()
        for trial in range(view["seeds"]):
            rng = np.random.default_rng([args.seed, index, trial])
            row = {k: v for k, v in view.items() if k not in ("seeds", "pose")}
            row["trial"] = trial
            cloud = pipe.preprocess(camera.noisy_depth(frame, rng), X_WO, seed=trial)
            row["cloud_points"] = len(cloud.points_W)
            start = time.perf_counter()
            init = pipe.initialize(cloud, seed=trial) if cloud.valid else None
            row["wall_s"] = time.perf_counter() - start
            row["verified"] = bool(init is not None and init.X_WS is not None)
            row["attempts"] = init.attempts if init else 0
            row["estimated_s"] = init.estimated_runtime_s if init else 0.0
            row["rejected_flips"] = init.rejected_flips if init else 0
            last = init.goicp if init else None
            row["stop"] = last.stop_reason if last is not None else "no cloud"
            row["note"] = (init.note if init else cloud.reason)[:80]
            for key in ("goicp_pos_m", "goicp_att_deg", "gicp_pos_m", "gicp_att_deg"):
                row[key] = math.nan
            if row["verified"]:
                row["goicp_pos_m"], row["goicp_att_deg"] = pose_errors(init.X_WS, X_WS_true)
                X_WS = init.X_WS
                for k in range(1 + args.gicp_updates):
                    update = (
                        cloud if k == 0 else pipe.preprocess(camera.noisy_depth(frame, rng), X_WO)
                    )
                    if not update.valid:
                        continue
                    X_new, result = pipe.refine(update, X_WS, tracking=k > 0)
                    if not np.all(np.isfinite(X_new)):
                        continue
                    alpha = 1.0 if k == 0 else smoothing_weight(TRACKING_PERIOD_S, tau)
                    X_WS = blend_poses(X_WS, X_new, alpha)
                row["gicp_pos_m"], row["gicp_att_deg"] = pose_errors(X_WS, X_WS_true)
            row["goicp_ok"] = _ok(row["goicp_pos_m"], row["goicp_att_deg"])
            row["gicp_ok"] = _ok(row["gicp_pos_m"], row["gicp_att_deg"])
            row["correct"] = row["verified"] and (row["goicp_ok"] or row["gicp_ok"])
            rows.append(row)
            if not args.quiet:
                print(
                    f"{view['kind']:7s} {view['range_m']:.1f} m {view['bearing_deg']:+5.0f} deg "
                    f"{view['offset_deg']:+5.0f} #{trial}: {row['cloud_points']:4d} pts "
                    f"{'ok ' if row['correct'] else 'BAD'} att {row['attempts']} "
                    f"est {row['estimated_s']:.2f} s wall {row['wall_s']:.1f} s GO-ICP "
                    f"{row['goicp_pos_m']:.3f} m {row['goicp_att_deg']:.2f} deg GICP "
                    f"{row['gicp_pos_m']:.3f} m {row['gicp_att_deg']:.2f} deg {row['note']}",
                    file=sys.stderr,
                    flush=True,
                )
    return rows


def _ok(position_m: float, attitude_deg: float) -> bool:
    return bool(position_m <= POSITION_OK_M and attitude_deg <= ATTITUDE_OK_DEG)


# --- Tables ---------------------------------------------------------------------------------------


def _stats(rows: list[dict]) -> dict:
    est = np.array([r["estimated_s"] for r in rows], dtype=float)
    attempts = np.array([r["attempts"] for r in rows], dtype=float)
    verified = [r for r in rows if r["verified"]]
    return {
        "trials": len(rows),
        "correct": sum(bool(r["correct"]) for r in rows),
        "verified": len(verified),
        "goicp_ok": sum(bool(r["goicp_ok"]) for r in rows),
        "est_median_s": float(np.median(est)) if len(est) else math.nan,
        "est_p95_s": float(np.percentile(est, 95)) if len(est) else math.nan,
        "est_max_s": float(est.max()) if len(est) else math.nan,
        "attempts_mean": float(attempts.mean()) if len(attempts) else math.nan,
        "attempts_max": int(attempts.max()) if len(attempts) else 0,
        "goicp_att_median_deg": _median([r["goicp_att_deg"] for r in verified]),
        "goicp_pos_median_m": _median([r["goicp_pos_m"] for r in verified]),
        "gicp_att_median_deg": _median([r["gicp_att_deg"] for r in verified]),
        "gicp_pos_median_m": _median([r["gicp_pos_m"] for r in verified]),
    }


def _median(values) -> float:
    values = [v for v in values if not math.isnan(v)]
    return float(np.median(values)) if values else math.nan


HEAD = (
    "| {key} | trials | correct | verified | GO-ICP ok | est. median [s] | est. p95 [s] "
    "| est. max [s] | attempts mean / max | GO-ICP err. median [mm / deg] "
    "| GICP err. median [mm / deg] |"
)


def _line(label: str, s: dict) -> str:
    return (
        f"| {label} | {s['trials']} | {s['correct']} ({100 * s['correct'] / s['trials']:.0f} %) "
        f"| {s['verified']} | {s['goicp_ok']} | {s['est_median_s']:.3f} | {s['est_p95_s']:.3f} "
        f"| {s['est_max_s']:.2f} | {s['attempts_mean']:.2f} / {s['attempts_max']} "
        f"| {1000 * s['goicp_pos_median_m']:.1f} / {s['goicp_att_median_deg']:.2f} "
        f"| {1000 * s['gicp_pos_median_m']:.1f} / {s['gicp_att_median_deg']:.2f} |"
    )


def tables(rows: list[dict]) -> tuple[list[str], dict]:
    lines, summary = [], {}
    for kind in ("full", "partial"):
        sub = [r for r in rows if r["kind"] == kind]
        if not sub:
            continue
        lines += [f"### {kind} views", "", HEAD.format(key="range [m], bearing [deg]")]
        lines.append("|---" * 11 + "|")
        cells = sorted({(r["range_m"], r["bearing_deg"]) for r in sub})
        for distance, bearing in cells:
            cell = [r for r in sub if r["range_m"] == distance and r["bearing_deg"] == bearing]
            lines.append(_line(f"{distance:.1f}, {bearing:+.0f}", _stats(cell)))
        lines += ["", HEAD.format(key="range [m]"), "|---" * 11 + "|"]
        for distance in sorted({r["range_m"] for r in sub}):
            at = [r for r in sub if r["range_m"] == distance]
            lines.append(_line(f"{distance:.1f}", _stats(at)))
        summary[kind] = _stats(sub)
        lines.append(_line("**all**", summary[kind]))
        lines.append("")
    return lines, summary


def write(out: Path, rows: list[dict], lines: list[str], summary: dict, args) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "trials.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        writer.writeheader()
        writer.writerows(rows)
    (out / "table.md").write_text("\n".join(lines) + "\n")
    summary = {"arguments": vars(args), **summary}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def read_trials(path: str) -> list[dict]:
    rows = []
    with open(path) as f:
        for raw in csv.DictReader(f):
            row = {}
            for key, value in raw.items():
                if value in ("True", "False"):
                    row[key] = value == "True"
                else:
                    try:
                        row[key] = float(value) if key not in ("kind", "stop", "note") else value
                    except ValueError:
                        row[key] = value
            rows.append(row)
    return rows


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.report:
        rows = read_trials(args.report)
    else:
        os.nice(19)
        start = time.perf_counter()
        rows = measure(args)
        print(f"{len(rows)} trials in {time.perf_counter() - start:.0f} s", file=sys.stderr)
    lines, summary = tables(rows)
    print("\n".join(lines))
    if args.out and not args.report:
        write(Path(args.out), rows, lines, summary, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
