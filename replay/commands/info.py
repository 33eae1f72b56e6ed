"""``replay info LOG``: topics, types, counts, duration and the roles ``run`` would use.

Exit codes: 0 listed (even when ``run`` could not use the log: that is
said in the output); 2 the log cannot be opened.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from replay import ReplayError
from replay.decode.roles import RoleOverrides, find_roles, require_roles
from replay.sources import detect_format, open_log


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
    source = open_log(paths)
    try:
        where = ", ".join(str(p) for p in source.paths)
        channels = source.channels()
        start, end = source.time_range_ns()
        roles = find_roles(channels, overrides or RoleOverrides(), where)
        try:
            require_roles(roles, channels, where)
            usable: str | None = None
        except ReplayError as err:
            usable = str(err).splitlines()[0]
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
            "run_problem": usable,
            "warnings": list(source.warnings),
        }
    finally:
        source.close()


def main(ns: argparse.Namespace) -> int:
    """Run ``replay info``; returns the exit code."""
    overrides = RoleOverrides(ns.detections_topic, ns.ego_topic, ns.keypoints_topic,
                              ns.ground_truth_topic)  # fmt: skip
    info = log_info(list(ns.log), overrides)
    if ns.json:
        print(json.dumps(info, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    con = Console()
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
    if info["run_problem"]:
        con.print(f"[red]run would stop:[/] {info['run_problem']}")
    return 0
