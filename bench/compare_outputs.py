"""Are two source trees' ``replay run`` outputs identical? (issue #20: "outputs are
byte-identical before/after on the fixtures and the KITTI logs").

For each input log and model, ``replay run LOG -o OUT --force --json --no-progress
--model M`` (plus the log's own options, e.g. ``--class-map``) runs in a child process per
source tree, with ``cwd`` and ``PYTHONPATH`` set to that tree, so each side imports its own
``replay``/``silm``/``tracking`` (the child checks that it did, and stops with exit code 3
when it did not). Each side has its own traced-model cache (``SILM_CACHE_DIR``).

Then the two outputs are compared with the ``mcap`` library alone (no project code, so
the verdict does not depend on either tree):

* the channels (topic, message encoding, metadata) and their schemas (name, encoding,
  data bytes);
* per channel, in file order, the sequence of (log_time, publish_time, sequence, payload
  bytes): the ``/silm/`` channels first, then the input channels copied into the output;
* the metadata records (the run record's ``config`` without its ``output`` path) and the
  attachments;
* the ``--json`` summaries and exit codes, without the timing and path fields
  (:data:`IGNORED_SUMMARY_KEYS`, at any depth).

In the metadata and the summaries, each tree's own path in front of ``replay/``, ``silm/``
or ``tracking/`` (the bundled checkpoint's path) is read as ``<tree>/``.

The output files themselves cannot be byte-identical: the run record holds the output's
path, which differs between the sides. A table shows per log and model the message count
of each ``/silm/`` channel (``baseline/candidate`` where they differ), whether everything
above is identical, and the first difference (channel, message index, field). Exit 0 when
every pair is identical, 1 when any differs, 2 when a run failed. Run::

    .venv/bin/python bench/compare_outputs.py --baseline-src /tmp/base [--candidate-src DIR]
        [--logs 'kitti_000[0-3]*,intersection*'] [--models cv,silm] [--jobs N] [--out DIR]
    .venv/bin/python bench/compare_outputs.py --self-check   # the candidate against itself

A baseline tree: ``mkdir -p /tmp/base && git archive <commit> | tar -x -C /tmp/base``.
"""

from __future__ import annotations

import argparse
import fnmatch
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "fixtures"
KITTI_LOGS = ROOT / ".." / "shared" / "data" / "kitti_logs"
SILM_CHANNELS = ("/silm/tracks", "/silm/predictions", "/silm/metrics", "/silm/markers")
FIXTURE_LOGS = {
    "intersection.mcap": (),
    "intersection_ros1.bag": ("--class-map", "1=car,2=pedestrian,3=cyclist"),
    "intersection_ros2": (),
    "intersection_vision_msgs.mcap": (),
}
KITTI_CLASS_MAP = ("--class-map", "1=car,2=truck,3=pedestrian,4=cyclist")  # the ROS 1 bags
MODELS = ("cv", "silm")
# Summary fields that differ run to run (timings, memory) or side to side (the output path).
IGNORED_SUMMARY_KEYS = frozenset(
    {"wall_s", "messages_per_s", "realtime_factor", "worker_private_mb", "output"}
)
MESSAGE_FIELDS = ("log_time", "publish_time", "sequence", "data")
PACKAGES = ("replay", "silm", "tracking")
# The child: check that this tree's packages are the ones imported, then ``replay`` itself.
CHILD = """\
import pathlib, sys
import replay, silm, tracking
root = pathlib.Path.cwd().resolve()
for m in (replay, silm, tracking):
    where = pathlib.Path(m.__file__).resolve()
    if root not in where.parents:
        sys.stderr.write(f"compare_outputs: {m.__name__} from {where}, not {root}\\n")
        raise SystemExit(3)
from replay.cli import entry
entry()
"""


class LogCase(NamedTuple):
    name: str  # file or directory name, what --logs matches
    path: Path
    options: tuple[str, ...]  # extra ``replay run`` options


class RunResult(NamedTuple):
    tree: Path  # the source tree that ran
    output: Path
    rc: int
    summary: dict[str, Any] | None  # the --json summary; None when none was printed
    stderr: str


class Difference(NamedTuple):
    channel: str  # a topic, or "channels", "metadata", "attachments", "summary", "run"
    at: int | None  # message index within the channel (file order)
    field: str  # e.g. "data", "log_time", "count 36 vs 35", "schema data"

    def __str__(self) -> str:
        at = "" if self.at is None else f"[{self.at}]"
        return f"{self.channel}{at} {self.field}"


class Comparison(NamedTuple):
    counts: dict[str, tuple[int, int]]  # /silm/ topic -> (baseline, candidate) messages
    differences: list[Difference]  # at most one a channel; empty: identical

    @property
    def identical(self) -> bool:
        return not self.differences


class Output(NamedTuple):
    """What of an output MCAP is compared (payloads as SHA-256 digests)."""

    channels: list[tuple[Any, ...]]  # sorted (topic, encoding, metadata, schema name/enc/data)
    messages: dict[str, list[tuple[int, int, int, bytes]]]  # topic -> file-order records
    metadata: list[tuple[str, dict[str, str]]]
    attachments: list[tuple[str, int, int, str, bytes]]


# ---------------------------------------------------------------- the logs
def default_logs(kitti_logs: Path = KITTI_LOGS) -> list[LogCase]:
    """The fixtures, then (when the directory exists) the KITTI logs."""
    cases = [LogCase(n, FIXTURES / n, opts) for n, opts in FIXTURE_LOGS.items()]
    if kitti_logs.is_dir():
        for p in sorted(kitti_logs.iterdir()):
            if p.suffix == ".bag":
                cases.append(LogCase(p.name, p, KITTI_CLASS_MAP))
            elif p.is_dir() and (p / "metadata.yaml").is_file():  # a rosbag2 directory
                cases.append(LogCase(p.name, p, ()))
    return cases


def select_logs(cases: Sequence[LogCase], globs: Sequence[str]) -> list[LogCase]:
    """The cases whose name matches any of ``globs`` (all when there are none)."""
    if not globs:
        return list(cases)
    return [c for c in cases if any(fnmatch.fnmatchcase(c.name, g) for g in globs)]


# ---------------------------------------------------------------- the runs
def run_replay(
    tree: Path, case: LogCase, model: str, output: Path, cache_dir: Path, timeout_s: float = 3600.0
) -> RunResult:
    """``replay run`` of ``tree`` on one log, in a child process; its summary and exit code."""
    output.parent.mkdir(parents=True, exist_ok=True)
    cache_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(tree), SILM_CACHE_DIR=str(cache_dir))
    cmd = [
        sys.executable,
        "-c",
        CHILD,
        "run",
        str(case.path.resolve()),
        "-o",
        str(output),
        "--force",
        "--json",
        "--no-progress",
        "--model",
        model,
        *case.options,
    ]
    try:
        res = subprocess.run(
            cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout_s, check=False
        )
    except subprocess.TimeoutExpired:
        return RunResult(tree, output, -1, None, f"timed out after {timeout_s:.0f} s")
    try:
        summary = json.loads(res.stdout)
    except json.JSONDecodeError:
        summary = None
    return RunResult(tree, output, res.returncode, summary, res.stderr)


def run_ok(r: RunResult) -> bool:
    """The run wrote its output and a summary (exit 1 = a run with ``problems``: it did)."""
    return r.rc in (0, 1) and r.summary is not None and r.output.is_file()


# ---------------------------------------------------------------- the comparison
def _untree(text: str, tree: Path | None) -> str:
    """``text`` with the tree's package paths (e.g. the bundled checkpoint's) as ``<tree>/``."""
    if tree is None:
        return text
    for package in PACKAGES:
        text = text.replace(f"{tree}/{package}/", f"<tree>/{package}/")
    return text


def _metadata(name: str, data: dict[str, str], tree: Path | None) -> dict[str, str]:
    """The record without what differs by where the output was written or the tree lies."""
    data = {k: _untree(v, tree) for k, v in data.items()}
    if name == "silm_replay_run" and "config" in data:
        try:
            config = json.loads(data["config"])
        except json.JSONDecodeError:
            return data
        if isinstance(config, dict):
            config.pop("output", None)
            data["config"] = json.dumps(config, sort_keys=True)
    return data


def read_output(path: Path, tree: Path | None = None) -> Output:
    """Channels, schemas, per-channel messages, metadata and attachments of an MCAP
    (``tree``: the source tree that wrote it, whose paths in the metadata are left out)."""
    messages: dict[str, list[tuple[int, int, int, bytes]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        for _, channel, m in reader.iter_messages(log_time_order=False):
            digest = hashlib.sha256(m.data).digest()
            messages.setdefault(channel.topic, []).append(
                (m.log_time, m.publish_time, m.sequence, digest)
            )
        summary = reader.get_summary()
        assert summary is not None, f"{path}: no summary section"
        channels = []
        for c in summary.channels.values():
            s = summary.schemas.get(c.schema_id)
            schema = (s.name, s.encoding, bytes(s.data)) if s is not None else ("", "", b"")
            channels.append((c.topic, c.message_encoding, sorted(c.metadata.items()), *schema))
        metadata = sorted(
            (r.name, _metadata(r.name, dict(r.metadata), tree)) for r in reader.iter_metadata()
        )
        attachments = [
            (a.name, a.log_time, a.create_time, a.media_type, hashlib.sha256(a.data).digest())
            for a in reader.iter_attachments()
        ]
    return Output(sorted(channels), messages, metadata, attachments)


def _channel_difference(topic: str, a: list[Any], b: list[Any]) -> Difference | None:
    for i, (ra, rb) in enumerate(zip(a, b, strict=False)):
        if ra != rb:
            field = next(f for f, x, y in zip(MESSAGE_FIELDS, ra, rb, strict=True) if x != y)
            return Difference(topic, i, field)
    if len(a) != len(b):
        return Difference(topic, min(len(a), len(b)), f"count {len(a)} vs {len(b)}")
    return None


def _channels_difference(a: list[Any], b: list[Any]) -> Difference | None:
    if a == b:
        return None
    ta, tb = [c[0] for c in a], [c[0] for c in b]
    if ta != tb:
        return Difference("channels", None, f"topics {sorted(set(ta) ^ set(tb))}")
    ca, cb = next((ca, cb) for ca, cb in zip(a, b, strict=True) if ca != cb)
    what = (
        "topic",
        "encoding",
        "channel metadata",
        "schema name",
        "schema encoding",
        "schema data",
    )
    field = next(w for w, x, y in zip(what, ca, cb, strict=True) if x != y)
    return Difference(ca[0], None, field)


def _json_differences(a: Any, b: Any, where: str = "") -> Iterator[str]:
    """The key paths at which two JSON values differ (ignored keys left out)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in IGNORED_SUMMARY_KEYS:
                continue
            if k not in a or k not in b:
                yield f"{where}{k} (only in {'candidate' if k not in a else 'baseline'})"
            else:
                yield from _json_differences(a[k], b[k], f"{where}{k}.")
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            yield from _json_differences(x, y, f"{where}{i}.")
    elif a != b:
        yield where.rstrip(".") or "(root)"


def compare_outputs(
    baseline: Path, candidate: Path, trees: tuple[Path, Path] | None = None
) -> Comparison:
    """Compare two output MCAPs message by message (see the module docstring); ``trees``:
    the source trees that wrote them."""
    ta, tb = trees if trees is not None else (None, None)
    a, b = read_output(baseline, ta), read_output(candidate, tb)
    counts = {t: (len(a.messages.get(t, [])), len(b.messages.get(t, []))) for t in SILM_CHANNELS}
    diffs: list[Difference] = []
    channel_diff = _channels_difference(a.channels, b.channels)
    if channel_diff is not None:
        diffs.append(channel_diff)
    copied = sorted((set(a.messages) | set(b.messages)) - set(SILM_CHANNELS))
    for topic in (*SILM_CHANNELS, *copied):
        d = _channel_difference(topic, a.messages.get(topic, []), b.messages.get(topic, []))
        if d is not None:
            diffs.append(d)
    if a.metadata != b.metadata:
        where = next(_json_differences(dict(a.metadata), dict(b.metadata)), "records")
        diffs.append(Difference("metadata", None, where))
    if a.attachments != b.attachments:
        diffs.append(Difference("attachments", None, "records"))
    return Comparison(counts, diffs)


def compare_runs(baseline: RunResult, candidate: RunResult) -> Comparison:
    """Compare two runs: exit codes, summaries (timings left out) and outputs."""
    if not (run_ok(baseline) and run_ok(candidate)):
        side = "baseline" if not run_ok(baseline) else "candidate"
        return Comparison({}, [Difference("run", None, f"{side} failed")])
    comp = compare_outputs(baseline.output, candidate.output, (baseline.tree, candidate.tree))
    if baseline.rc != candidate.rc:
        comp.differences.append(Difference("run", None, f"exit {baseline.rc} vs {candidate.rc}"))
    sa, sb = (json.loads(_untree(json.dumps(r.summary), r.tree)) for r in (baseline, candidate))
    paths = _json_differences(sa, sb)
    comp.differences.extend(Difference("summary", None, where) for where in paths)
    return comp


# ---------------------------------------------------------------- the driver
class Pair(NamedTuple):
    case: LogCase
    model: str
    baseline: RunResult
    candidate: RunResult


def run_pairs(
    cases: Sequence[LogCase],
    models: Sequence[str],
    trees: tuple[Path, Path],
    work: Path,
    jobs: int = 1,
    timeout_s: float = 3600.0,
    progress: Callable[[str], None] | None = None,
) -> list[Pair]:
    """Run every (log, model) once per tree, ``jobs`` children at a time."""
    sides = ("baseline", "candidate")
    tasks = [(c, m, i) for c in cases for m in models for i in range(2)]

    def one(task: tuple[LogCase, str, int]) -> RunResult:
        case, model, i = task
        out = work / sides[i] / model / f"{case.name}.silm.mcap"
        r = run_replay(trees[i], case, model, out, work / sides[i] / "silm-cache", timeout_s)
        if progress is not None:
            progress(f"{sides[i]:9} {model:4} {case.name}: exit {r.rc}")
        return r

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        results = list(pool.map(one, tasks))
    return [
        Pair(c, m, results[k], results[k + 1]) for k, (c, m, _) in enumerate(tasks) if k % 2 == 0
    ]


def _count(n: tuple[int, int]) -> str:
    return str(n[0]) if n[0] == n[1] else f"{n[0]}/{n[1]}"


def table(rows: Iterable[tuple[Pair, Comparison]]) -> str:
    """The results as a Markdown table."""
    head = [
        "log",
        "model",
        *(t.removeprefix("/silm/") for t in SILM_CHANNELS),
        "identical",
        "first difference",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for pair, comp in rows:
        counts = [_count(comp.counts[t]) if t in comp.counts else "-" for t in SILM_CHANNELS]
        first = "" if comp.identical else str(comp.differences[0])
        if len(comp.differences) > 1:
            first += f" (+{len(comp.differences) - 1} more)"
        cells = [pair.case.name, pair.model, *counts, "yes" if comp.identical else "NO", first]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    side = p.add_mutually_exclusive_group(required=True)
    side.add_argument("--baseline-src", type=Path, help="the other commit's source tree")
    side.add_argument(
        "--self-check",
        action="store_true",
        help="compare the candidate against itself (two runs each)",
    )
    p.add_argument("--candidate-src", type=Path, default=ROOT, help="default: this repo")
    p.add_argument(
        "--logs",
        action="append",
        default=[],
        help="comma-separated globs on log names (repeatable; default all)",
    )
    p.add_argument("--models", default=",".join(MODELS), help="cv,silm (default both)")
    p.add_argument("--jobs", type=int, default=1, help="parallel children (default 1)")
    p.add_argument("--kitti-logs", type=Path, default=KITTI_LOGS)
    p.add_argument("--timeout-s", type=float, default=3600.0, help="per child")
    p.add_argument("--out", type=Path, help="keep the outputs here (default: a temp dir)")
    p.add_argument("--all-differences", action="store_true", help="list every difference")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    candidate = args.candidate_src.resolve()
    baseline = candidate if args.self_check else args.baseline_src.resolve()
    for tree in {baseline, candidate}:
        if not (tree / "replay" / "cli.py").is_file():
            print(f"compare_outputs: {tree} is not a silm-replay source tree", file=sys.stderr)
            return 2
    models = [m for m in args.models.split(",") if m]
    if not models or set(models) - set(MODELS):
        print(f"compare_outputs: --models takes {','.join(MODELS)}", file=sys.stderr)
        return 2
    globs = [g for arg in args.logs for g in arg.split(",") if g]
    cases = select_logs(default_logs(args.kitti_logs), globs)
    if not cases:
        print(f"compare_outputs: no log matches {globs}", file=sys.stderr)
        return 2
    print(
        f"baseline:  {baseline}{' (self-check)' if args.self_check else ''}\n"
        f"candidate: {candidate}\nlogs: {len(cases)}, models: {','.join(models)}",
        file=sys.stderr,
    )
    with tempfile.TemporaryDirectory(prefix="compare_outputs_") as tmp:
        work = args.out.resolve() if args.out is not None else Path(tmp)
        pairs = run_pairs(
            cases,
            models,
            (baseline, candidate),
            work,
            args.jobs,
            args.timeout_s,
            progress=lambda s: print(s, file=sys.stderr, flush=True),
        )
        rows = [(p, compare_runs(p.baseline, p.candidate)) for p in pairs]
        failed = [
            (side, p, r)
            for p in pairs
            for side, r in (("baseline", p.baseline), ("candidate", p.candidate))
            if not run_ok(r)
        ]
    print(table(rows))
    ignored = ", ".join(sorted(IGNORED_SUMMARY_KEYS))
    print(
        f"\nignored: summary keys {ignored}; the run record's config.output; "
        "each tree's own path before replay/, silm/, tracking/"
    )
    for side, p, r in failed:
        print(f"\n{side} {p.model} {p.case.name} failed: exit {r.rc}\n{r.stderr[-2000:]}")
    if args.all_differences:
        for p, comp in rows:
            for d in comp.differences:
                print(f"{p.case.name} {p.model}: {d}")
    differ = sum(not comp.identical for _, comp in rows)
    print(f"{len(rows) - differ} of {len(rows)} identical")
    if failed:
        return 2
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
