"""``replay`` command line: argv → typed arguments → library calls; errors → exit codes.

Exit codes (all subcommands):
    0  success
    1  the work ran but reported a failure (e.g. ``score``: some logs failed)
    2  bad usage or bad input (unreadable log, missing topic, existing output …)
    130 interrupted (Ctrl-C)

Each subcommand lives in ``replay/commands/<name>.py`` with ``configure(parser)``
and ``main(namespace) -> int``; modules are imported only when their command runs.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from replay import ReplayError, __version__

COMMANDS: dict[str, str] = {
    "run": "replay run LOG: track, predict with SILM, write LOG.silm.mcap with metrics",
    "info": "replay info LOG: topics, types, counts, duration and the roles run would use",
    "score": "replay score ARCHIVE...: batch-score many logs, write results and a report",
    "view": "replay view LOG: review an augmented log in Rerun",
    "generate": "replay generate OUT: write a synthetic intersection scenario log",
}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="replay",
        description="Replay recorded drives: track agents, predict them jointly with SILM, "
        "and write tracks, predictions and metrics back into a new MCAP.",
        epilog="exit codes: 0 done; 1 ran but some work failed; 2 bad usage or input; "
        "130 interrupted",
    )
    parser.add_argument("--version", action="version", version=f"silm-replay {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, help_text in COMMANDS.items():
        try:
            module = importlib.import_module(f"replay.commands.{name}")
        except ModuleNotFoundError as err:
            if err.name != f"replay.commands.{name}":
                raise
            continue  # command not built into this install
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.configure(p)
        p.set_defaults(_module=module)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code."""
    parser = _parser()
    ns = parser.parse_args(argv)
    try:
        return int(ns._module.main(ns))
    except ReplayError as err:
        print(f"replay {ns.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"replay {ns.command}: interrupted", file=sys.stderr)
        return 130


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())
