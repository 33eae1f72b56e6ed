"""``replay info LOG``: topics, types, counts, duration and the roles ``run`` would use.

Exit codes: 0 listed (even when ``run`` could not use the log: that is
said in the output); 2 the log cannot be opened.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from replay import ReplayError
from replay.decode.probe import probe_frames
from replay.decode.roles import RoleOverrides, find_roles, require_roles
from replay.decode.typestore import MessageDecoder
from replay.json_safe import dumps
from replay.sources import detect_format, open_log

PIPED_WIDTH = 10_000
"""Console width when stdout is no terminal: wide enough for any topic or type name."""


def configure(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``replay info``."""
    parser.epilog = "exit codes: 0 listed (also a log run cannot use); 2 unreadable log"
    parser.add_argument("log", nargs="+", type=Path, help="log path (several: split parts)")
    parser.add_argument("--detections-topic")
    parser.add_argument("--ego-topic")
    parser.add_argument("--keypoints-topic")
    parser.add_argument("--ground-truth-topic")
    parser.add_argument("--json", action="store_true", help="print JSON on stdout")


def log_info(paths: list[Path], overrides: RoleOverrides | None = None) -> dict[str, Any]:
    """Everything ``info`` reports, as a JSON-ready dict.

    Raises:
        ReplayError: the log cannot be opened, or a forced topic does not exist.
    """
    with open_log(paths) as source:
        where = ", ".join(str(p) for p in source.paths)
        channels = source.channels()
        start, end = source.time_range_ns()
        roles = find_roles(channels, overrides or RoleOverrides(), where)
        frames: dict[str, Any] = {}
        try:
            require_roles(roles, channels, where)
            usable: str | None = None
        except ReplayError as err:
            usable = str(err).splitlines()[0]
        else:  # where the run would put the detections (the world frame, TF)
            probe = probe_frames(source, roles, MessageDecoder.for_channels(channels))
            frames = probe.as_dict()
            usable = probe.problem()
        return {
            "paths": [str(p) for p in source.paths],
            "format": detect_format(paths[0]),
            "profile": source.profile,
            "start_ns": start,
            "end_ns": end,
            "duration_s": (end - start) / 1e9,
            "messages": sum(c.message_count for c in channels),
            "topics": [
                {
                    "topic": c.topic,
                    "type": c.msgtype,
                    "encoding": c.message_encoding,
                    "schema": c.schema_encoding or "(none: project definitions)",
                    "count": c.message_count,
                }
                for c in channels
            ],
            "roles": roles.describe(),
            "role_notes": roles.notes,
            "frames": frames,
            "run_problem": usable,
            "warnings": list(source.warnings),
        }


def _console() -> Any:
    """rich's Console on stdout: on a terminal its width; piped or redirected, whole lines
    (rich would fit the table into 80 columns, cutting topic names). A closed pipe raises
    BrokenPipeError for the CLI entry (rich itself would exit 1)."""
    from rich.console import Console

    class StdoutConsole(Console):
        def on_broken_pipe(self) -> None:  # rich's documented hook
            self.quiet = True
            raise BrokenPipeError

    if sys.stdout.isatty():
        return StdoutConsole()
    return StdoutConsole(width=PIPED_WIDTH, soft_wrap=True)


def main(ns: argparse.Namespace) -> int:
    """Run ``replay info``; returns the exit code."""
    overrides = RoleOverrides(
        ns.detections_topic, ns.ego_topic, ns.keypoints_topic, ns.ground_truth_topic
    )
    info = log_info(list(ns.log), overrides)
    if ns.json:
        print(dumps(info, indent=2))
        return 0
    from rich.table import Table

    con = _console()
    con.print(f"[bold]{', '.join(info['paths'])}[/]  ({info['format']}, {info['profile']})")
    con.print(f"duration {info['duration_s']:.3f} s, {info['messages']} messages")
    for w in info["warnings"]:
        con.print(f"[yellow]warning:[/] {w}")
    t = Table()
    for col in ("topic", "type", "encoding", "schema", "count"):
        t.add_column(col)
    for row in info["topics"]:
        t.add_row(row["topic"], row["type"], row["encoding"], row["schema"], str(row["count"]))
    con.print(t)
    for role, val in info["roles"].items():
        con.print(f"role {role}: {val or '-'}")
    for note in info["role_notes"]:
        con.print(f"note: {note}")
    fr = info["frames"]
    if fr:
        con.print(
            f"world frame: {fr['world_frame'] or '-'} ({fr['note']}); "
            f"ego frame {fr['ego_frame']} from {fr['ego_from']}"
        )
        for name, how in fr["placement"].items():
            con.print(f"detections in {name}: {how}")
    if info["run_problem"]:
        con.print(f"[red]run would stop:[/] {info['run_problem']}")
    return 0
