"""``drake-dock replay``: analyse a hardware run's LCM log offline."""

import argparse

NAME = "replay"
HELP = "Re-play a hardware LCM log through the I/O decoding: counts, rates, command latency."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", help="LCM event log written by `drake-dock hardware`")
    parser.add_argument("--json", default=None, help="also write the report as JSON here")


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from drake_dock.cli import UserError
    from drake_dock.hardware.replay import analyze_log, format_report

    if not Path(args.log).is_file():
        raise UserError(f"log not found: {args.log}")
    try:
        report = analyze_log(args.log)
    except (OSError, ValueError) as error:
        raise UserError(f"{args.log}: not a readable LCM log ({error})") from None
    print(format_report(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2, default=float))
    return 0
