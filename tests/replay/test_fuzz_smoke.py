"""The fuzz campaign's seeded smoke (bench/fuzz.py, issue #16): a few hundred damaged
inputs and file-system faults through ``replay run`` / ``replay view``, in process with a
watchdog; none may give a traceback, a hang, a modified input, a partial or invalid
output or an orphaned process."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _fuzz():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("fuzz", ROOT / "bench" / "fuzz.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fuzz"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_seeded_smoke_of_the_fuzz_campaign(tmp_path: Path) -> None:
    fuzz = _fuzz()
    args = argparse.Namespace(
        cases=245,
        seed=7,
        families=",".join(fuzz.IN_PROCESS),
        models="cv",
        timeout=60.0,
        out=str(tmp_path),
        jsonl="",
        quiet=True,
    )
    records = fuzz.campaign(args)
    assert len(records) == 245
    bad = [(r["i"], r["fam"], r["bad"]) for r in records if r["bad"]]
    assert not bad, fuzz.table(records) + "\n" + "\n".join(map(str, bad[:20]))
    codes = {r["code"] for r in records}
    assert 0 in codes and 2 in codes  # both outcomes are exercised


def test_the_mutations_are_seeded() -> None:
    import random

    fuzz = _fuzz()
    data = bytes(range(256)) * 40
    for fn in (fuzz.flip, fuzz.truncate, fuzz.chunk, fuzz.record):
        assert fn(data, random.Random(3)) == fn(data, random.Random(3))
