"""``replay`` command line: argv → typed arguments → library calls; errors → exit codes.

Exit codes (all subcommands):
    0  success
    1  the work ran but reported a failure (e.g. ``score``: some logs failed)
    2  bad usage or bad input (unreadable log, missing topic, existing output …)
    130 interrupted (Ctrl-C)
    143 terminated (SIGTERM, from the console script): cleaned up as after Ctrl-C
    141 stdout was closed early (a pipe into ``head`` …): the rest of the output is
        dropped quietly, with the code a shell gives a program SIGPIPE ended (128 + 13)

Each subcommand lives in ``replay/commands/<name>.py`` with ``configure(parser)``
and ``main(namespace) -> int``; only the module of the command being run is imported.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from collections.abc import Sequence

from replay import ReplayError, __version__

EXIT_BROKEN_PIPE = 141
"""Exit code when the reader of stdout went away (128 + SIGPIPE, as ``yes | head -1``)."""
EXIT_TERMINATED = 143
"""Exit code after SIGTERM (128 + 15), once the work is cleaned up as after Ctrl-C."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is so that the cleanup of Ctrl-C runs."""


COMMANDS: dict[str, str] = {
    "run": "replay run LOG: track, predict with SILM, write LOG.silm.mcap with metrics",
    "info": "replay info LOG: topics, types, counts, duration and the roles run would use",
    "score": "replay score ARCHIVE...: batch-score many logs, write results and a report",
    "view": "replay view LOG: review an augmented log in Rerun",
    "generate": "replay generate OUT: write a synthetic intersection scenario log",
}


def _parser(selected: str | None) -> argparse.ArgumentParser:
    """The parser; only the ``selected`` command's module is imported and configured."""
    parser = argparse.ArgumentParser(
        prog="replay",
        description="Replay recorded drives: track agents, predict them jointly with SILM, "
        "and write tracks, predictions and metrics back into a new MCAP.",
        epilog="exit codes: 0 done; 1 ran but some work failed; 2 bad usage or input; "
        "130 interrupted; 141 stdout closed early (e.g. piped into head); 143 terminated",
    )
    parser.add_argument("--version", action="version", version=f"silm-replay {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == selected:
            # imported lazily: each command pulls in its own heavy libraries (torch, rerun …)
            module = importlib.import_module(f"replay.commands.{name}")
            module.configure(p)
            p.set_defaults(_module=module)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code."""
    args = list(sys.argv[1:] if argv is None else argv)
    selected = next((a for a in args if not a.startswith("-")), None)
    command = selected if selected in COMMANDS else "?"
    try:
        # the command's imports (numpy, rosbags, ...) take a while: Ctrl-C there is 130 too
        ns = _parser(selected if selected in COMMANDS else None).parse_args(args)
        code = int(ns._module.main(ns))
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return EXIT_TERMINATED if code == 130 and _terminated else code
    except BrokenPipeError:
        _stdout_to_devnull()
        return EXIT_BROKEN_PIPE
    except ReplayError as err:
        print(f"replay {command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"replay {command}: {'terminated' if _terminated else 'interrupted'}", file=sys.stderr
        )
        return EXIT_TERMINATED if _terminated else 130


_terminated = False
"""Set by the SIGTERM handler that :func:`entry` installs."""


def _on_sigterm(signum: int, frame: object) -> None:
    global _terminated
    if _terminated:  # a second SIGTERM while cleaning up: let the cleanup finish
        return
    _terminated = True
    raise Terminated


def _stdout_to_devnull() -> None:
    """Point stdout's descriptor at ``/dev/null``, so the exit's flush of what is still
    buffered cannot fail again (Python's documented way: ``signal``, "Note on SIGPIPE")."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # replaced by a non-file (tests)
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


def entry() -> None:
    """Console-script entry point. Process-wide, it installs a SIGTERM handler (SIGTERM
    then cleans up as Ctrl-C does and exits 143); the library never does."""
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        code = main()
    except KeyboardInterrupt:  # between main's own handlers (its first lines, its return)
        code = EXIT_TERMINATED if _terminated else 130
    sys.exit(code)
