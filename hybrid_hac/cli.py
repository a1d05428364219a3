"""The ``hybrid-hac`` command line.

Each subcommand is a small function taking the parsed arguments; subcommands are
registered in :func:`build_parser` only once they work.
"""

from __future__ import annotations

import argparse
import logging
import sys

__all__ = ["build_parser", "main"]

log = logging.getLogger("hybrid_hac")


def _cmd_robot(args: argparse.Namespace) -> int:
    from hybrid_hac.robot import load_robot

    robot = load_robot(args.name)
    sys.stdout.write(robot.summary() + "\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every working subcommand."""
    from hybrid_hac.robot import available_robots

    parser = argparse.ArgumentParser(
        prog="hybrid-hac",
        description="Hierarchical active-compliance control for quadruped robots.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("robot", help="print a robot model summary (masses, joints, limits)")
    p.add_argument("--name", default="go1", choices=available_robots())
    p.set_defaults(func=_cmd_robot)

    for register in _EXTRA_COMMANDS:
        register(sub)
    return parser


# Subcommand registrars added by other modules (train, eval, demo, export).
_EXTRA_COMMANDS: list = []


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``hybrid-hac`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    from hybrid_hac.errors import HybridHacError

    try:
        return int(args.func(args) or 0)
    except HybridHacError as exc:
        log.error("%s", exc)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
