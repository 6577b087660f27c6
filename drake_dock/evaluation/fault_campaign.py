"""How does the docking behave under faults? Every fault kind of the issue (and the no-fault
baseline) as a campaign of N episodes on the same seeds (``drake-dock faults``): per kind the
share of each outcome class, the median duration and attempts, in faults.md / faults.csv and
faults.png.

Each variant is the scenario with its ``faults:`` list replaced by the variant's (the fault's
start, duration and parameters drawn per episode from the ranges below, as campaigns draw the
world). The ranges are those the issue's acceptance names ("one occluded fiducial <= 3 s", ...);
``expect`` says what should happen: recoverable kinds should mostly dock (first try or after a
retry), unrecoverable ones must end in ``safe_abort``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed

from drake_dock.config.faults import FaultConfig
from drake_dock.config.scenario import Scenario
from drake_dock.evaluation.campaign import read_rows, run_campaign
from drake_dock.evaluation.campaign_plots import row_outcome
from drake_dock.evaluation.metrics import OUTCOMES
from drake_dock.evaluation.outputs import write_table

# In the default world (sim.yaml's starts) the robot leaves SEARCH after 1-2 s, starts DOCK
# after ~9 s and touches the station after ~23 s: faults of the approach start in DOCK, those of
# the flight anywhere before the contact. (Each row's ``faults`` says which faults struck.)
APPROACH_S = [10.0, 20.0]
FLIGHT_S = [3.0, 20.0]


@dataclass
class FaultVariant:
    """One row of the fault campaign: its faults, and what should happen."""

    name: str
    faults: list[FaultConfig] = field(default_factory=list)
    # "dock" (recoverable: docked or docked_after_retry) or "safe_abort" (unrecoverable).
    expect: str = "dock"


def _fault(kind: str, **fields) -> FaultConfig:
    return FaultConfig(kind=kind, **fields)


VARIANTS = [
    FaultVariant("baseline"),
    FaultVariant(
        "occlude_fiducial",
        [_fault("occlude_fiducial", index=-1, start_s=APPROACH_S, duration_s=[1.0, 3.0])],
    ),
    FaultVariant(
        "distractor_blobs",
        [_fault("distractor_blobs", count=3, start_s=[0.0])],
    ),
    FaultVariant(
        "lighting", [_fault("lighting", scale=[0.3], start_s=FLIGHT_S, duration_s=[30.0])]
    ),
    FaultVariant(
        "depth_dropout",
        [_fault("depth_dropout", fraction=[0.2, 0.5], start_s=FLIGHT_S, duration_s=[0.5, 2.0])],
    ),
    FaultVariant(
        "camera_freeze", [_fault("camera_freeze", start_s=APPROACH_S, duration_s=[0.2, 0.5])]
    ),
    FaultVariant(
        "camera_blackout", [_fault("camera_blackout", start_s=APPROACH_S, duration_s=[0.5, 2.0])]
    ),
    FaultVariant(
        "odometry_dropout",
        [_fault("odometry_dropout", start_s=FLIGHT_S, duration_s=[0.1, 0.3])],
    ),
    FaultVariant(
        "odometry_jump",
        [
            _fault(
                "odometry_jump",
                start_s=FLIGHT_S,
                dx_m=[-0.03, 0.03],
                dy_m=[-0.03, 0.03],
                dyaw_deg=[-1.0, 1.0],
            )
        ],
    ),
    FaultVariant(
        "station_bump",
        [
            _fault(
                "station_bump",
                start_s=APPROACH_S,
                dx_m=[-0.03, 0.03],
                dy_m=[-0.03, 0.03],
                dyaw_deg=[-1.0, 1.0],
            )
        ],
    ),
    FaultVariant(
        "solver_stall",
        [_fault("solver_stall", extra_ms=[50.0, 100.0], start_s=FLIGHT_S, duration_s=[1.0, 3.0])],
    ),
    FaultVariant("goicp_flip", [_fault("goicp_flip", start_s=[0.0])]),
    # The estimate puts the station a metre or more deeper than it is, for good: no attempt can
    # dock, and only the proximity guard keeps the robot off the station.
    FaultVariant(
        "estimate_offset",
        [_fault("estimate_offset", start_s=[0.0], dx_m=[-1.3, -1.0], dy_m=[-0.05, 0.05])],
        expect="safe_abort",
    ),
    FaultVariant(
        "thruster_stuck_off",
        [_fault("thruster_failure", index=-1, mode="stuck_off", start_s=FLIGHT_S)],
    ),
    FaultVariant(
        "thruster_stuck_on",
        [_fault("thruster_failure", index=-1, mode="stuck_on", start_s=FLIGHT_S)],
        expect="safe_abort",
    ),
    FaultVariant(
        "odometry_loss",
        [_fault("odometry_dropout", start_s=APPROACH_S)],
        expect="safe_abort",
    ),
]
VARIANT_NAMES = tuple(variant.name for variant in VARIANTS)
COLUMNS = (
    "variant",
    "expect",
    "episodes",
    "struck",
    *(f"share_{name}" for name in OUTCOMES),
    "expected_share",
    "docking_duration_s",
    "attempts",
    "abort_reasons",
    "unsafe_reasons",
)


def variant_scenario(scenario: Scenario, variant: FaultVariant) -> Scenario:
    """``scenario`` with the variant's faults (its own faults replaced)."""
    out = copy.deepcopy(scenario)
    out.faults = copy.deepcopy(variant.faults)
    return out


def variant_row(variant: FaultVariant, rows: list[dict]) -> dict:
    """faults.csv's row of a variant from its campaign's episode rows."""
    outcomes = [row_outcome(r) for r in rows]
    n = len(rows)
    share = {f"share_{name}": outcomes.count(name) / n if n else 0.0 for name in OUTCOMES}
    wanted = ("docked", "docked_after_retry") if variant.expect == "dock" else ("safe_abort",)
    durations = [r["docking_duration_s"] for r in rows if _number(r.get("docking_duration_s"))]
    attempts = [r["attempts"] for r in rows if _number(r.get("attempts"))]
    reasons: dict[str, int] = {}
    unsafe: dict[str, int] = {}
    for r in rows:
        if not r.get("success"):
            key = str(r.get("abort_reason") or "unknown").split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
        for text in _unsafe_reasons(r):
            unsafe[text] = unsafe.get(text, 0) + 1
    return {
        "variant": variant.name,
        "expect": variant.expect,
        "episodes": n,
        # Episodes in which a fault began before the end (the row's faults column).
        "struck": sum(1 for r in rows if r.get("faults")),
        **share,
        "expected_share": sum(outcomes.count(name) for name in wanted) / n if n else 0.0,
        "docking_duration_s": float(np.median(durations)) if durations else None,
        "attempts": float(np.median(attempts)) if attempts else None,
        "abort_reasons": "; ".join(f"{k} {v}" for k, v in sorted(reasons.items())),
        "unsafe_reasons": "; ".join(f"{k} {v}" for k, v in sorted(unsafe.items())),
    }


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and np.isfinite(value)


def _unsafe_reasons(row: dict) -> list[str]:
    """The row's unsafe reasons without their times ("thrust on stale odometry")."""
    text = row.get("unsafe_reasons")
    if not text or text == "[]":
        return []
    items = text.strip("[]").split("', '") if isinstance(text, str) else list(text)
    return [item.strip("'\" ").split(" at ")[0] for item in items if item.strip("'\" ")]


def run_fault_campaign(
    scenario: Scenario,
    out: Path,
    *,
    episodes_per_fault: int,
    variants: list[str] | None = None,
    base_seed: int | None = None,
    workers: int = 2,
    progress=None,
) -> list[dict]:
    """Run each variant (default: all) as a campaign under ``out/<variant>`` (resumable), on
    the same seeds; write faults.csv, faults.md, faults.json and faults.png; return the rows."""
    chosen = [v for v in VARIANTS if variants is None or v.name in variants]
    seed = scenario.seed if base_seed is None else base_seed
    rows = []
    for variant in chosen:
        if progress:
            progress(variant.name)
        folder = out / variant.name
        run_campaign(
            yaml_dump_typed(variant_scenario(scenario, variant)),
            episodes=episodes_per_fault,
            out=folder,
            base_seed=seed,
            workers=workers,
        )
        episode_rows = [
            r for r in read_rows(folder / "episodes.csv") if int(r["episode"]) < episodes_per_fault
        ]
        rows.append(variant_row(variant, episode_rows))
    write_tables(out, rows)
    return rows


def write_tables(out: Path, rows: list[dict]) -> None:
    write_table(out, "faults", COLUMNS, rows, format_markdown(rows))
    plot_outcomes(rows, out / "faults.png")


def format_markdown(rows: list[dict]) -> str:
    """The table of faults.md: per variant the episodes a fault struck in (began before the
    end), the share of each outcome class [%], the share of what was expected, median docking
    duration [s] and attempts, and why episodes failed."""

    def cell(value, digits=1):
        return "-" if value is None else f"{value:.{digits}f}"

    header = ["fault", "expect", "n", "struck", *OUTCOMES, "as expected", "duration [s]"]
    header.append("attempts")
    lines = [
        "| " + " | ".join(header) + " | failures (abort reasons) |",
        "|" + "---|" * (len(header) + 1),
    ]
    for r in rows:
        shares = [f"{100 * r[f'share_{name}']:.0f} %" for name in OUTCOMES]
        lines.append(
            f"| {r['variant']} | {r['expect']} | {r['episodes']} | {r.get('struck', '-')} | "
            + " | ".join(shares)
            + f" | {100 * r['expected_share']:.0f} % | {cell(r['docking_duration_s'])} "
            f"| {cell(r['attempts'])} | {r['abort_reasons'] or '-'}"
            + (f"; unsafe: {r['unsafe_reasons']}" if r["unsafe_reasons"] else "")
            + " |"
        )
    return "\n".join(lines) + "\n"


OUTCOME_COLOURS = {
    "docked": "tab:green",
    "docked_after_retry": "yellowgreen",
    "safe_abort": "tab:blue",
    "timeout": "tab:orange",
    "unsafe": "tab:red",
    "crash": "black",
}


def plot_outcomes(rows: list[dict], path: Path) -> None:
    """A horizontal bar per variant, split by outcome class."""
    if not rows:
        return
    # matplotlib on first use: its import (~0.3 s) is paid only where plots are drawn.
    import matplotlib

    matplotlib.use("Agg")
    # matplotlib on first use: its import (~0.3 s) is paid only where plots are drawn.
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 0.4 * len(rows) + 1.5))
    names = [f"{r['variant']} ({r['expect']})" for r in rows][::-1]
    left = np.zeros(len(rows))
    for outcome in OUTCOMES:
        share = np.array([100 * r[f"share_{outcome}"] for r in rows][::-1])
        ax.barh(names, share, left=left, color=OUTCOME_COLOURS[outcome], label=outcome)
        left += share
    ax.set(xlabel="episodes [%]", xlim=(0, 100), title="Outcome per fault kind")
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.06), ncol=3, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
