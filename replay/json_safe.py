"""JSON that strict parsers read: undefined numbers (NaN, ±inf) are written as ``null``.

Python's ``json`` writes ``NaN`` and ``Infinity`` by default, which JSON does
not have (``jq``, browsers and most other languages reject the document).
Every ``--json`` output and JSON file of the CLI goes through :func:`dumps`,
which maps them to ``None`` at the dict's source and then refuses any left
over (``allow_nan=False``), so one that slips through fails loudly here
instead of in the reader.
"""

from __future__ import annotations

import json
import math
from typing import Any


def json_ready(value: Any) -> Any:
    """``value`` with every non-finite float (in dicts, lists, tuples) replaced by ``None``."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    return value


def dumps(value: Any, **kwargs: Any) -> str:
    """``json.dumps`` of :func:`json_ready` ``(value)``, with ``allow_nan=False``."""
    return json.dumps(json_ready(value), allow_nan=False, **kwargs)
