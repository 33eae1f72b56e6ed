"""Read an ``.rrd`` back into arrow tables (for tests and for checking a saved view)."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
from rerun.chunk import RrdReader

from replay import ReplayError


def read_rrd(path: Path) -> dict[str, pa.Table]:
    """Entity path (without the leading ``/``) → all its rows, sorted by ``message_log_time``.

    Static chunks are included with a null time. Column names are Rerun's
    (``message_log_time``, ``Boxes3D:centers``, ...).

    Raises:
        ReplayError: the file is not a readable recording.
    """
    try:
        chunks = RrdReader(path).stream().to_chunks()
    except (OSError, ValueError, RuntimeError) as err:
        raise ReplayError(f"Could not read {path}: {err}") from None
    parts: dict[str, list[pa.Table]] = {}
    for chunk in chunks:
        table = pa.Table.from_batches([chunk.to_record_batch()])
        control = [c for c in table.column_names if c.startswith("rerun.controls")]
        table = table.drop_columns(control)
        parts.setdefault(chunk.entity_path.lstrip("/"), []).append(table)
    out: dict[str, pa.Table] = {}
    for entity, tables in parts.items():
        table = pa.concat_tables(tables, promote_options="permissive")
        if "message_log_time" in table.column_names:
            table = table.sort_by("message_log_time")
        out[entity] = table
    return out


def blueprint_views(path: Path) -> list[tuple[str, str, str]]:
    """(view class, space origin, display name) of every view in the file's blueprint.

    Raises:
        ReplayError: the file is not readable or has no blueprint.
    """
    try:
        reader = RrdReader(path)
        stores = reader.blueprints()
        if not stores:
            raise ReplayError(f"{path}: no blueprint in the recording")
        chunks = reader.stream(store=stores[0]).to_chunks()
    except (OSError, ValueError, RuntimeError) as err:
        raise ReplayError(f"Could not read {path}: {err}") from None
    out: list[tuple[str, str, str]] = []
    for chunk in chunks:
        batch = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" not in batch.schema.names:
            continue
        cols = [
            batch.column(f"ViewBlueprint:{n}").to_pylist()
            for n in ("class_identifier", "space_origin", "display_name")
        ]
        for kind, origin, name in zip(*cols, strict=True):
            out.append((kind[0], origin[0] if origin else "", name[0] if name else ""))
    return sorted(out)
