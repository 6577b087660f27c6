"""``drake-dock campaign``: randomised episodes in parallel -> episodes.csv, summary.json, plots."""

import argparse
from pathlib import Path

from drake_dock.config.options import WEIGHTING_MODES

NAME = "campaign"
HELP = "Run N randomised episodes (process pool or Ray); resumable from episodes.csv."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", required=True, help="scenario YAML file")
    parser.add_argument("--episodes", type=int, required=True, help="number of episodes")
    parser.add_argument("--mode", choices=WEIGHTING_MODES, default=None)
    parser.add_argument("--seed", type=int, default=None, help="base seed (episode i: seed + i)")
    parser.add_argument("--workers", type=int, default=2, help="parallel workers (default 2)")
    parser.add_argument(
        "--ray-address",
        default=None,
        help="run as Ray tasks: 'local' (in-process cluster), 'auto' or host:port",
    )
    parser.add_argument("--out", default="out/campaign", help="output folder")
    parser.add_argument(
        "--report-only",
        action="store_true",
        help="run no episode: write summary.json, failures.md and campaign.png from the "
        "episodes already in --out's episodes.csv (a stopped campaign's picture so far)",
    )


def run(args: argparse.Namespace) -> int:
    from pydrake.common.yaml import yaml_dump_typed
    from tqdm import tqdm

    from drake_dock.commands import UserError
    from drake_dock.config.scenario import load_scenario
    from drake_dock.evaluation.campaign import run_campaign

    if args.episodes < 1:
        raise UserError(f"--episodes must be at least 1, got {args.episodes}")
    if args.workers < 1:
        raise UserError(f"--workers must be at least 1, got {args.workers}")
    scenario = load_scenario(args.scenario)
    if args.report_only and not (Path(args.out) / "episodes.csv").is_file():
        raise UserError(f"--report-only: no episodes.csv in {args.out}")
    base_seed = scenario.seed if args.seed is None else args.seed
    with tqdm(total=args.episodes, unit="episode", desc="campaign") as bar:
        resumed = []

        def progress(done, total):
            if not resumed:  # the first call: the episodes a resumed campaign already has
                resumed.append(done)
                bar.initial = done  # the pace counts the episodes this run finishes
            bar.n = done
            bar.refresh()

        summary = run_campaign(
            yaml_dump_typed(scenario),
            episodes=args.episodes,
            out=Path(args.out),
            base_seed=base_seed,
            mode=args.mode,
            workers=args.workers,
            ray_address=args.ray_address,
            progress=progress,
            report_only=args.report_only,
        )
    print(
        f"success rate {100 * summary['success_rate']:.0f} % over {summary['episodes']} "
        f"of {summary['episodes_planned']} episodes; median docking "
        f"{summary.get('docking_duration_s')} s"
    )
    print(Path(args.out) / "summary.json")
    return 0
