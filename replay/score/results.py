"""Results of a batch: the journal (resume), the flat table and the weighted totals.

Files in the output directory:

* ``journal.jsonl``: one :class:`~replay.score.jobs.LogResult` per line,
  appended as each job finishes (so Ctrl-C or a crash keeps what was done);
  the source of truth for resuming.
* ``results.parquet`` (``results.csv`` without pyarrow): the flat table,
  rows of ``kind`` ``log`` (one per log, class ``all``), ``class`` (one per
  log and class) and ``horizon`` (one per log and future step).
* ``summary.json``: counts, failures and the totals.

Totals weight every log by its scored agents (a mean over all scored agents
of the archive), never by logs.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from replay import ReplayError
from replay.json_safe import dumps
from replay.score.jobs import STATUS_OK, ClassStat, HorizonStat, LogResult

COLUMNS = (
    "log",
    "kind",
    "agent_class",
    "horizon_s",
    "scored",
    "predicted",
    "min_ade_m",
    "min_fde_m",
    "miss_rate",
    "mean_de_m",
    "status",
    "error",
    "duration_s",
    "log_duration_s",
    "model",
    "config_hash",
    "input_hash",
    "paths",
    "augmented_path",
)
CLASS_ORDER = (
    "all",
    "vehicle",
    "pedestrian",
    "cyclist",
    "unknown",
    "moving",
    "moving vehicle",
    "moving pedestrian",
    "moving cyclist",
    "moving unknown",
)
"""Row order of the class tables; "all" and "moving" leave unknown objects out."""
NAN = float("nan")


class ResultsError(ReplayError):
    """The output directory's results could not be read or written."""


def result_key(r: LogResult) -> tuple[str, str, str, str]:
    """What makes two results interchangeable for resuming."""
    return (r.name, r.input_hash, r.model, r.config_hash)


def _class(d: dict[str, Any] | None) -> ClassStat | None:
    if d is None:
        return None
    return ClassStat(
        d["agent_class"],
        int(d["scored"]),
        *(NAN if d[k] is None else float(d[k]) for k in ("min_ade_m", "min_fde_m", "miss_rate")),
    )


def result_from_json(d: dict[str, Any]) -> LogResult:
    """Inverse of :meth:`LogResult.to_json`."""
    per_class = tuple(c for c in (_class(x) for x in d.get("per_class", [])) if c is not None)
    horizons = tuple(
        HorizonStat(
            float(h["horizon_s"]),
            int(h["scored"]),
            NAN if h["mean_de_m"] is None else float(h["mean_de_m"]),
        )
        for h in d.get("horizons", [])
    )
    return LogResult(
        name=d["name"],
        paths=tuple(d.get("paths", ())),
        input_hash=d["input_hash"],
        model=d["model"],
        config_hash=d["config_hash"],
        status=d["status"],
        error=d.get("error", ""),
        duration_s=float(d.get("duration_s", 0.0)),
        log_duration_s=float(d.get("log_duration_s", 0.0)),
        predicted=int(d.get("predicted", 0)),
        augmented_path=d.get("augmented_path", ""),
        overall=_class(d.get("overall")),
        per_class=per_class,
        horizons=horizons,
        extra=dict(d.get("extra", {})),
    )


class Journal:
    """Append-only record of finished jobs in ``OUT/journal.jsonl``."""

    def __init__(self, out_dir: Path) -> None:
        self.path = out_dir / "journal.jsonl"
        self.torn_lines = 0  # lines :meth:`load` could not read (a crash mid-write)

    def load(self) -> list[LogResult]:
        """Every result recorded so far; a torn line (from a crash) is skipped and counted
        in :attr:`torn_lines` (its log is scored again)."""
        if not self.path.exists():
            return []
        out: list[LogResult] = []
        self.torn_lines = 0
        try:
            lines = self.path.read_bytes().decode("utf-8", errors="replace").splitlines()
        except OSError as err:
            raise ResultsError(f"{self.path}: could not read the journal: {err}") from None
        for line in lines:
            if not line.strip():
                continue
            try:
                out.append(result_from_json(json.loads(line)))
            except (json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError):
                self.torn_lines += 1
        return out

    def append(self, result: LogResult) -> None:
        """Record one result on a line of its own (flushed at once), after a torn last line
        too."""
        try:
            with self.path.open("ab") as f:
                if f.tell() > 0:
                    with self.path.open("rb") as r:
                        r.seek(-1, 2)
                        if r.read(1) != b"\n":
                            f.write(b"\n")  # the torn line stays torn, this one is whole
                f.write((dumps(result.to_json()) + "\n").encode())
                f.flush()
        except OSError as err:
            raise ResultsError(f"Could not write {self.path}: {err}") from None


def rows(results: Iterable[LogResult]) -> list[dict[str, Any]]:
    """The flat table: log, class and horizon rows of every result."""
    out: list[dict[str, Any]] = []
    for r in results:
        common = {
            "log": r.name,
            "status": r.status,
            "error": r.error,
            "model": r.model,
            "config_hash": r.config_hash,
            "input_hash": r.input_hash,
            "paths": ";".join(r.paths),
            "augmented_path": r.augmented_path,
            "duration_s": r.duration_s,
            "log_duration_s": r.log_duration_s,
            "predicted": r.predicted,
        }
        o = r.overall
        out.append(
            {
                **common,
                "kind": "log",
                "agent_class": "all",
                "horizon_s": NAN,
                "scored": o.scored if o else 0,
                "min_ade_m": o.min_ade_m if o else NAN,
                "min_fde_m": o.min_fde_m if o else NAN,
                "miss_rate": o.miss_rate if o else NAN,
                "mean_de_m": NAN,
            }
        )
        for c in r.per_class:
            out.append(
                {
                    **common,
                    "kind": "class",
                    "agent_class": c.agent_class,
                    "horizon_s": NAN,
                    "scored": c.scored,
                    "min_ade_m": c.min_ade_m,
                    "min_fde_m": c.min_fde_m,
                    "miss_rate": c.miss_rate,
                    "mean_de_m": NAN,
                }
            )
        for h in r.horizons:
            out.append(
                {
                    **common,
                    "kind": "horizon",
                    "agent_class": "all",
                    "horizon_s": h.horizon_s,
                    "scored": h.scored,
                    "min_ade_m": NAN,
                    "min_fde_m": NAN,
                    "miss_rate": NAN,
                    "mean_de_m": h.mean_de_m,
                }
            )
    return [{k: row.get(k) for k in COLUMNS} for row in out]


def write_table(results: Sequence[LogResult], out_dir: Path) -> Path:
    """Write ``results.parquet`` (pyarrow, which rerun-sdk brings) or else ``results.csv``."""
    table_rows = rows(results)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return _write_csv(table_rows, out_dir / "results.csv")
    path = out_dir / "results.parquet"
    columns = {c: [r[c] for r in table_rows] for c in COLUMNS}
    types = {c: pa.string() for c in _TEXT} | {c: pa.int64() for c in _INTS}
    arrays = {c: pa.array(v, type=types.get(c, pa.float64())) for c, v in columns.items()}
    try:
        pq.write_table(pa.table(arrays), path)
    except OSError as err:
        raise ResultsError(f"Could not write {path}: {err}") from None
    return path


_TEXT = (
    "log",
    "kind",
    "agent_class",
    "status",
    "error",
    "model",
    "config_hash",
    "input_hash",
    "paths",
    "augmented_path",
)
_INTS = ("scored", "predicted")


def _write_csv(table_rows: list[dict[str, Any]], path: Path) -> Path:
    import csv

    try:
        with path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(COLUMNS))
            writer.writeheader()
            writer.writerows(table_rows)
    except OSError as err:
        raise ResultsError(f"Could not write {path}: {err}") from None
    return path


def _typed(row: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for c in COLUMNS:
        v = row.get(c)
        if c in _TEXT:
            out[c] = "" if v is None else str(v)
        elif c in _INTS:
            out[c] = int(float(v)) if v not in (None, "") else 0
        else:
            out[c] = float(v) if v not in (None, "") else NAN
    return out


def read_table(out_dir: Path) -> list[dict[str, Any]]:
    """The rows of an output directory's results table (parquet or CSV), typed.

    Raises:
        ResultsError: the directory holds no readable results table.
    """
    parquet, csv_path = out_dir / "results.parquet", out_dir / "results.csv"
    try:
        if parquet.exists():
            import pyarrow.parquet as pq

            return [_typed(r) for r in pq.read_table(parquet).to_pylist()]
        if csv_path.exists():
            import csv

            with csv_path.open(newline="") as f:
                return [_typed(r) for r in csv.DictReader(f)]
    except (OSError, ValueError, ImportError) as err:
        raise ResultsError(f"Could not read the results in {out_dir}: {err}") from None
    raise ResultsError(f"{out_dir}: no results.parquet or results.csv")


def _weighted(stats: Iterable[ClassStat]) -> dict[str, float | int]:
    n = 0
    ade = fde = miss = 0.0
    for s in stats:
        if s.scored <= 0 or not math.isfinite(s.min_ade_m):
            continue
        n += s.scored
        ade += s.scored * s.min_ade_m
        fde += s.scored * s.min_fde_m
        miss += s.scored * s.miss_rate
    if n == 0:
        return {"scored": 0, "min_ade_m": NAN, "min_fde_m": NAN, "miss_rate": NAN}
    return {"scored": n, "min_ade_m": ade / n, "min_fde_m": fde / n, "miss_rate": miss / n}


def totals(results: Sequence[LogResult]) -> dict[str, dict[str, float | int]]:
    """Class (``all`` first) → scored-agent-weighted minADE/minFDE/MR over the ok logs."""
    ok = [r for r in results if r.status == STATUS_OK]
    out = {"all": _weighted(r.overall for r in ok if r.overall is not None)}
    names = sorted(
        {c.agent_class for r in ok for c in r.per_class},
        key=lambda n: CLASS_ORDER.index(n) if n in CLASS_ORDER else 99,
    )
    for name in names:
        out[name] = _weighted(c for r in ok for c in r.per_class if c.agent_class == name)
    return out


def horizon_totals(results: Sequence[LogResult]) -> list[dict[str, float | int]]:
    """Per future step: scored-weighted mean displacement of the best mode over the ok logs."""
    acc: dict[float, list[float]] = {}
    for r in results:
        if r.status != STATUS_OK:
            continue
        for h in r.horizons:
            if h.scored > 0 and math.isfinite(h.mean_de_m):
                a = acc.setdefault(round(h.horizon_s, 6), [0.0, 0.0])
                a[0] += h.scored
                a[1] += h.scored * h.mean_de_m
    return [
        {"horizon_s": k, "scored": int(v[0]), "mean_de_m": v[1] / v[0]}
        for k, v in sorted(acc.items())
    ]


def summary(results: Sequence[LogResult], **info: object) -> dict[str, object]:
    """The ``summary.json`` payload."""
    failed = [r for r in results if r.status != STATUS_OK]
    return {
        "logs": len(results),
        "ok": len(results) - len(failed),
        "failed": len(failed),
        "failed_logs": [{"log": r.name, "error": r.error} for r in failed],
        "totals": totals(results),
        "horizons": horizon_totals(results),
        "scoring_s": sum(r.duration_s for r in results),
        **info,
    }


def write_summary(payload: dict[str, object], out_dir: Path) -> Path:
    """Write ``summary.json`` (NaN as null)."""
    path = out_dir / "summary.json"
    try:
        path.write_text(dumps(payload, indent=2) + "\n")
    except OSError as err:
        raise ResultsError(f"Could not write {path}: {err}") from None
    return path
