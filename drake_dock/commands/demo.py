"""``drake-dock demo``: the README's first command — one simulated docking on diagrams/sim.yaml."""

import argparse
from pathlib import Path

NAME = "demo"
HELP = "Run the main job: one simulated docking on diagrams/sim.yaml, with a one-screen summary."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="out/demo", help="output folder (default out/demo)")


def run(args: argparse.Namespace) -> int:
    from drake_dock.paths import DIAGRAMS_DIR
    from drake_dock.scenario import load_scenario

    scenario = load_scenario(DIAGRAMS_DIR / "sim.yaml")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from drake_dock.commands.view import view

    for path in view(scenario, out):
        print(path)
    return 0
