"""Campaign plots: the success map over start position and heading (the station drawn in), the
outcome over start range and heading, attempts and durations."""

from pathlib import Path

import numpy as np

from drake_dock.evaluation.metrics import OUTCOMES
from drake_dock.evaluation.plots import _pyplot, station_footprint_W

OUTCOME_STYLE = {
    "docked": ("tab:green", "o"),
    "docked_after_retry": ("yellowgreen", "s"),
    "safe_abort": ("tab:orange", "^"),
    "timeout": ("tab:gray", "v"),
    "unsafe": ("tab:red", "X"),
    "crash": ("black", "x"),
}


def row_outcome(row: dict) -> str:
    """A row's outcome class (rows of older campaigns: from success / error)."""
    outcome = row.get("outcome")
    if outcome in OUTCOMES:
        return outcome
    if row.get("error"):
        return "crash"
    return "docked" if row.get("success") else "timeout"


def start_in_station(row: dict, station_xy_yaw) -> tuple[float, float, float]:
    """(range [m], bearing [deg], heading off facing the station [deg]) of a row's start: the
    start's distance and direction seen from the station (from its +x), and how far the robot's
    camera (its -x) is turned away from looking at the station."""
    sx, sy, syaw = station_xy_yaw
    dx, dy = row["start_x"] - sx, row["start_y"] - sy
    bearing = np.arctan2(dy, dx) - syaw
    facing = np.arctan2(-dy, -dx) + np.pi  # the heading whose -x points at the station
    off = np.radians(row["start_yaw_deg"]) - facing
    wrap = lambda a: np.degrees(np.arctan2(np.sin(a), np.cos(a)))  # noqa: E731
    return float(np.hypot(dx, dy)), float(wrap(bearing)), float(wrap(off))


def plot_campaign(rows: list[dict], out: Path, station_xy_yaw=(0.0, 0.0, 0.0)) -> Path | None:
    """campaign.png: success map (map frame, arrows = camera direction, marker = outcome, number
    = attempts when more than one), outcome over range and heading, attempts and durations."""
    rows = [r for r in rows if r.get("start_x") is not None]
    if not rows:
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(13, 10))
    _success_map(axes[0, 0], rows, station_xy_yaw)
    _range_heading(axes[0, 1], rows, station_xy_yaw)
    attempts = [int(r["attempts"]) for r in rows if isinstance(r.get("attempts"), int | float)]
    ax = axes[1, 0]
    if attempts:
        counts, _, _ = ax.hist(
            attempts, bins=np.arange(0.5, max(attempts) + 1.5), color="tab:blue", rwidth=0.8
        )
        ax.set_xticks(range(1, max(attempts) + 1))
        for attempt, count in zip(range(1, max(attempts) + 1), counts, strict=True):
            ax.annotate(f"{int(count)}", (attempt, count), ha="center", va="bottom")
    ax.set(xlabel="attempts", ylabel="episodes", title="Attempts per episode")
    ax = axes[1, 1]
    docked = [r for r in rows if row_outcome(r) in ("docked", "docked_after_retry")]
    durations = [r["docking_duration_s"] for r in docked if r.get("docking_duration_s")]
    if durations:
        ax.hist(durations, bins=20, color="tab:green")
    ax.set(xlabel="docking duration [s]", ylabel="episodes", title="Docking duration (docked)")
    fig.tight_layout()
    path = out / "campaign.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _success_map(ax, rows, station_xy_yaw) -> None:
    outline = station_footprint_W(station_xy_yaw)
    ax.fill(outline[:, 0], outline[:, 1], color="0.3", label="station")
    sx, sy, syaw = station_xy_yaw
    ax.arrow(sx, sy, 0.3 * np.cos(syaw), 0.3 * np.sin(syaw), head_width=0.05, color="0.3")
    counts = {}
    for outcome in OUTCOMES:
        group = [r for r in rows if row_outcome(r) == outcome]
        counts[outcome] = len(group)
        if not group:
            continue
        colour, marker = OUTCOME_STYLE[outcome]
        xs = np.array([r["start_x"] for r in group])
        ys = np.array([r["start_y"] for r in group])
        ax.scatter(xs, ys, c=colour, marker=marker, s=30, label=f"{outcome} ({len(group)})")
        yaw = np.radians([r["start_yaw_deg"] for r in group])
        ax.quiver(
            xs, ys, -np.cos(yaw), -np.sin(yaw), color=colour, alpha=0.5, width=0.003, scale=25
        )
        for r in group:
            if isinstance(r.get("attempts"), int | float) and r["attempts"] > 1:
                ax.annotate(
                    str(int(r["attempts"])),
                    (r["start_x"], r["start_y"]),
                    fontsize=7,
                    xytext=(3, 3),
                    textcoords="offset points",
                )
    n_ok = counts.get("docked", 0) + counts.get("docked_after_retry", 0)
    ax.set(
        xlabel="start x [m]",
        ylabel="start y [m]",
        title=f"Success map: {n_ok}/{len(rows)} docked (arrows: camera; numbers: attempts)",
    )
    ax.set_aspect("equal")
    ax.legend(fontsize=8, loc="best")


def _range_heading(ax, rows, station_xy_yaw) -> None:
    for outcome in OUTCOMES:
        group = [r for r in rows if row_outcome(r) == outcome]
        if not group:
            continue
        colour, marker = OUTCOME_STYLE[outcome]
        polar = np.array([start_in_station(r, station_xy_yaw) for r in group])
        ax.scatter(polar[:, 2], polar[:, 0], c=colour, marker=marker, s=30, label=outcome)
    ax.set(
        xlabel="start heading off facing the station [deg]",
        ylabel="start range from the station [m]",
        xlim=(-180, 180),
        title="Outcome over start range and heading",
    )
    ax.legend(fontsize=8)
