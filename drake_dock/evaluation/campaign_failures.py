"""failures.md of a campaign: every episode that did not dock, or was unsafe, with its cause (#14:
"every failure explained by cause")."""

from collections import Counter

from drake_dock.evaluation.campaign_plots import row_outcome, start_in_station

DOCKED = ("docked", "docked_after_retry")


def _cell(value, fmt: str = "{}") -> str:
    if value is None or value == "":
        return "-"
    text = fmt.format(value) if not isinstance(value, str) else value
    return text.replace("|", "/").replace("\n", " ")


def failures_table(rows: list[dict], station_xy_yaw) -> str:
    """Markdown: a count per outcome class, then one row per failed or unsafe episode: its seed,
    start (map frame, and range / bearing / heading off the station as the success map draws
    them), outcome, abort reason, the result of each attempt, why it was unsafe, and how far the
    final station estimate was from the truth (a wrong estimate is the usual cause)."""
    failed = [r for r in rows if row_outcome(r) not in DOCKED or r.get("unsafe")]
    counts = Counter(row_outcome(r) for r in rows)
    lines = [
        f"# Failures: {len(failed)} of {len(rows)} episodes",
        "",
        "Outcomes: " + ", ".join(f"{name} {n}" for name, n in sorted(counts.items())),
        "",
        "| episode | seed | start x, y [m], yaw [deg] | range [m] / bearing / heading off [deg] "
        "| outcome | abort reason | attempts | unsafe | final estimate error [m] / [deg] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in failed:
        start = "-"
        where = "-"
        if r.get("start_x") is not None:
            start = f"{r['start_x']:.2f}, {r['start_y']:.2f}, {r['start_yaw_deg']:.0f}"
            rng, bearing, off = start_in_station(r, station_xy_yaw)
            where = f"{rng:.2f} / {bearing:.0f} / {off:.0f}"
        reason = r.get("abort_reason") or r.get("error")
        error = "-"
        if r.get("pose_error_position_m") is not None:
            error = f"{r['pose_error_position_m']:.3f} / "
            error += _cell(r.get("pose_error_attitude_deg"), "{:.1f}")
        lines.append(
            f"| {r['episode']} | {r['seed']} | {start} | {where} | {row_outcome(r)} | "
            f"{_cell(reason)[:160]} | {_cell(r.get('attempt_results'))} | "
            f"{_cell(r.get('unsafe_reasons'))[:160]} | {error} |"
        )
    return "\n".join(lines) + "\n"
