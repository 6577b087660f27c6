"""Monte Carlo campaigns: randomised episodes in worker processes or as Ray tasks.

Episode i runs with seed ``base_seed + i``: the start pose (from ``randomize``) and the sensor noise
follow from that seed alone, so the same campaign gives the same rows whatever runs it (process
pool, Ray, serial) — provided the controller's wall-clock over-time fallback never triggers
(``control.max_solve_time_s``), the one place where machine load can change an episode.
A crashed episode is a row with ``success = False`` and its error, never lost; an existing
``episodes.csv`` is resumed (finished episodes are not run again).
"""

import csv
import json
import math
import multiprocessing
import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_typed

from drake_dock.config.scenario import Scenario
from drake_dock.evaluation.campaign_failures import failures_table
from drake_dock.evaluation.campaign_plots import plot_campaign, row_outcome
from drake_dock.evaluation.episode import prepare_scenario, run_episode
from drake_dock.evaluation.metrics import EXTRA_ROW_KEYS, METRIC_KEYS, OUTCOMES
from drake_dock.util.lifetime import die_with_parent

ROW_KEYS = (
    "episode",
    "seed",
    "mode",
    "start_x",
    "start_y",
    "start_yaw_deg",
    "redraws",
    *METRIC_KEYS,
    *EXTRA_ROW_KEYS,
    "wall_time_s",
    "error",
)
# The metrics a row carries.
ROW_METRIC_KEYS = (*METRIC_KEYS, *EXTRA_ROW_KEYS)


def run_one_episode(scenario_yaml: str, episode: int, base_seed: int, mode: str | None) -> dict:
    """Run episode ``episode`` of a campaign (in any process); returns its CSV row as a dict."""

    start = time.perf_counter()
    seed = base_seed + episode
    row = {key: None for key in ROW_KEYS}
    row.update(episode=episode, seed=seed, mode=mode)
    try:
        base = yaml_load_typed(schema=Scenario, data=scenario_yaml)
        scenario, redraws = prepare_scenario(base, mode=mode, seed=seed)
        scenario.world_draw = "random"  # the world's ranges are drawn per episode
        row.update(
            mode=scenario.weighting.mode,
            start_x=scenario.robot_initial_pose.x,
            start_y=scenario.robot_initial_pose.y,
            start_yaw_deg=scenario.robot_initial_pose.yaw_deg,
            redraws=redraws,
        )
        metrics = run_episode(scenario, plots=False).metrics
        row.update({key: metrics.get(key) for key in ROW_METRIC_KEYS})
    except Exception as error:  # an episode that crashes is a recorded failure, not a lost row
        row.update(
            success=False,
            outcome="crash",
            abort_reason="crashed",
            error=f"{type(error).__name__}: {error} | {traceback.format_exc(limit=3)!r}",
        )
    row["wall_time_s"] = time.perf_counter() - start
    return row


def read_rows(path: Path) -> list[dict]:
    """Rows of an existing episodes.csv (values parsed back from text)."""
    if not path.is_file():
        return []
    with path.open(newline="") as handle:
        return [{k: _parse(v) for k, v in row.items()} for row in csv.DictReader(handle)]


def _parse(text: str):
    if text in ("", "None"):
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        value = float(text)
    except ValueError:
        return text
    return int(value) if value.is_integer() and "." not in text and "e" not in text else value


def write_rows(path: Path, rows: Iterable[dict]) -> None:
    rows = sorted(rows, key=lambda r: int(r["episode"]))
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=ROW_KEYS, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow(row)


def summarise(rows: list[dict]) -> dict:
    """summary.json: episodes, success_rate, the median of each numeric metric over the episodes
    that have it (durations: the docked ones; steady-state errors: every episode that ran,
    failures included), and ``magnet_capture``: True or False when every episode says so,
    "mixed" when they differ, None when none says."""
    summary = {
        "episodes": len(rows),
        "success_rate": float(np.mean([bool(r["success"]) for r in rows])) if rows else 0.0,
    }
    for key in ROW_METRIC_KEYS:
        if key in ("success", "abort_reason", "magnet_capture"):
            continue
        values = [
            float(r[key])
            for r in rows
            if isinstance(r.get(key), int | float)
            and not isinstance(r.get(key), bool)
            and math.isfinite(float(r[key]))
        ]
        summary[key] = float(np.median(values)) if values else None
    magnet = {r.get("magnet_capture") for r in rows} - {None}
    summary["magnet_capture"] = magnet.pop() if len(magnet) == 1 else "mixed" if magnet else None
    reasons: dict[str, int] = {}
    for r in rows:
        if not r["success"]:
            reason = str(r.get("abort_reason") or "unknown").split(":")[0]
            reasons[reason] = reasons.get(reason, 0) + 1
    summary["failure_reasons"] = reasons
    outcomes = [row_outcome(r) for r in rows]
    summary["outcomes"] = {name: outcomes.count(name) for name in OUTCOMES}
    summary["unsafe_episodes"] = sum(bool(r.get("unsafe")) for r in rows)
    attempts = [int(r["attempts"]) for r in rows if isinstance(r.get("attempts"), int | float)]
    summary["attempts_histogram"] = {str(n): attempts.count(n) for n in sorted(set(attempts))}
    return summary


def run_campaign(
    scenario_yaml: str,
    *,
    episodes: int,
    out: Path,
    base_seed: int = 0,
    mode: str | None = None,
    workers: int = 2,
    ray_address: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    report_only: bool = False,
) -> dict:
    """Run (or resume) a campaign; writes episodes.csv, summary.json (with this run's
    ``throughput``), failures.md and plots; returns summary. A finished campaign run again only
    writes them anew from its episodes.csv; so does ``report_only`` for an unfinished one (of
    the episodes it has, ``episodes_planned`` beside them), running none."""
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    csv_path = out / "episodes.csv"
    done = {int(r["episode"]): r for r in read_rows(csv_path) if r.get("episode") is not None}
    todo = [] if report_only else [i for i in range(episodes) if i not in done]
    rows = dict(done)

    def record(row: dict) -> None:
        rows[int(row["episode"])] = row
        write_rows(csv_path, rows.values())  # after every episode: nothing is lost on a crash
        if progress:
            progress(len(rows), episodes)

    if progress:
        progress(len(rows), episodes)  # a resumed campaign starts at the episodes it has
    if ray_address is not None:
        _run_with_ray(scenario_yaml, todo, base_seed, mode, workers, ray_address, record)
    elif workers <= 1:
        for i in todo:
            record(run_one_episode(scenario_yaml, i, base_seed, mode))
    else:
        context = multiprocessing.get_context("spawn")
        # The episode processes end with the campaign (a killed campaign leaves no orphans).
        with ProcessPoolExecutor(
            max_workers=workers, mp_context=context, initializer=die_with_parent
        ) as pool:
            futures = [
                pool.submit(run_one_episode, scenario_yaml, i, base_seed, mode) for i in todo
            ]
            for future in as_completed(futures):
                record(future.result())

    final_rows = [rows[i] for i in sorted(rows) if i < episodes]
    summary = summarise(final_rows)
    summary["episodes_planned"] = episodes
    summary["throughput"] = throughput(
        [rows[i] for i in todo], time.perf_counter() - started, workers, ray_address
    )
    (out / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    station = yaml_load_typed(schema=Scenario, data=scenario_yaml).station_pose.xy_yaw()
    (out / "failures.md").write_text(failures_table(final_rows, station))
    plot_campaign(final_rows, out, station)
    return summary


def throughput(run_rows: list[dict], wall_s: float, workers: int, ray_address) -> dict:
    """This run's pace (a resumed campaign: the episodes it ran, not the earlier ones): episodes
    run, its wall time, episodes per hour, the median episode's own wall time, and how it ran."""
    times = [float(r["wall_time_s"]) for r in run_rows if r.get("wall_time_s") is not None]
    return {
        "episodes_run": len(run_rows),
        "wall_s": wall_s,
        "episodes_per_hour": 3600.0 * len(run_rows) / wall_s if run_rows and wall_s > 0 else None,
        "episode_wall_s_median": float(np.median(times)) if times else None,
        "workers": workers,
        "ray_address": ray_address,
    }


def _run_with_ray(scenario_yaml, todo, base_seed, mode, workers, address, record) -> None:
    try:
        # ray is the optional [distributed] extra.
        import ray
    except ImportError as error:
        raise RuntimeError(
            "--ray-address needs the 'distributed' extra (pip install ray)"
        ) from error
    started_here = False
    if not ray.is_initialized():
        if address == "local":
            ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
        started_here = True
    try:
        remote = ray.remote(num_cpus=1)(run_one_episode)
        pending = [remote.remote(scenario_yaml, i, base_seed, mode) for i in todo]
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            for ref in finished:
                record(ray.get(ref))
    finally:
        if started_here:
            ray.shutdown()
