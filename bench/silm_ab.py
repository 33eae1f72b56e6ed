"""Protocol C side by side: SILM's code at a git revision vs. the working tree, one process.

Both versions load the same bundled checkpoint and run the same synthetic scene
(``silm.bench.synthetic_scene``: N agents, 2 Hz, one thread). The revision's
``silm`` package is extracted with ``git archive`` and imported under another
name, so the two never share modules (torch.compile's guards look modules up
by name). Calls of all variants are interleaved; each variant's CPU time per
call (``time.thread_time``) is summarised by its median and 10th percentile,
the steadier figure on a shared machine, where interference only adds time.

Each version runs as it infers: ``model.for_inference()`` where the version has
it. Variants: eager and, with ``--compile``, ``torch.compile`` with the default
options and with ``silm.model.INFERENCE_COMPILE_OPTIONS`` for both versions
(the revision is compiled with those options too, whatever it shipped). Run::

    .venv/bin/python bench/silm_ab.py REV [--agents 64] [--calls 300] [--compile]
"""

from __future__ import annotations

import argparse
import importlib
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT = ROOT / "silm" / "checkpoints" / "silm_apolloscape.pt"


def import_revision(rev: str, into: Path) -> str:
    """Extract ``silm/`` at ``rev`` as package ``silm_<hash>`` under ``into``; its name."""
    sha = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", rev],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    name = f"silm_{sha}"
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "silm"], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    pkg = into / name
    (into / "silm").rename(pkg)
    for f in pkg.rglob("*.py"):
        f.write_text(re.sub(r"\b(from|import) silm\b", rf"\1 {name}", f.read_text()))
    sys.path.insert(0, str(into))
    return name


def load(package: str) -> tuple[torch.nn.Module, object]:
    ckpt: ModuleType = importlib.import_module(f"{package}.checkpoint")
    bench: ModuleType = importlib.import_module(f"{package}.bench")
    model, _ = ckpt.load_checkpoint(CHECKPOINT)
    return model.eval(), bench


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rev", help="git revision to compare against, e.g. HEAD~1")
    p.add_argument("--agents", type=int, default=64)
    p.add_argument("--calls", type=int, default=300)
    p.add_argument("--compile", action="store_true", help="also compare compiled models")
    ns = p.parse_args(argv)
    torch.set_num_threads(1)
    from silm.model import INFERENCE_COMPILE_OPTIONS

    with tempfile.TemporaryDirectory() as tmp:
        old_name = import_revision(ns.rev, Path(tmp))
        versions = {ns.rev: load(old_name), "tree": load("silm")}
        variants: dict[str, Callable[[], object]] = {}
        outputs = {}
        for label, (model, bench) in versions.items():
            scene = bench.synthetic_scene(ns.agents, 5, 6, 0.5)  # type: ignore[attr-defined]
            fast = model.for_inference() if hasattr(model, "for_inference") else model
            variants[f"{label} eager"] = lambda m=fast, s=scene: m(s)
            if ns.compile:
                default = torch.compile(fast, dynamic=False)
                tuned = torch.compile(fast, dynamic=False, options=INFERENCE_COMPILE_OPTIONS)
                variants[f"{label} compiled"] = lambda m=default, s=scene: m(s)
                variants[f"{label} compiled+options"] = lambda m=tuned, s=scene: m(s)
            with torch.inference_mode():
                outputs[label] = model(scene)
        times: dict[str, list[float]] = {k: [] for k in variants}
        with torch.inference_mode():
            for fn in variants.values():
                for _ in range(10):
                    fn()
            for _ in range(ns.calls):
                for key, fn in variants.items():
                    t0 = time.thread_time()
                    fn()
                    times[key].append(time.thread_time() - t0)
    a, b = outputs[ns.rev], outputs["tree"]
    print(
        f"N={ns.agents}, 2 Hz, 1 thread, {ns.calls} interleaved calls each; "
        f"max |loc difference| {float((a.loc - b.loc).abs().max()):.2e} m"
    )
    print("| variant | median ms | p10 ms | tree / rev (p10) |")
    print("|---|---|---|---|")
    for key, ts in times.items():
        label, kind = key.split(" ", 1)
        base = np.percentile(times[f"{ns.rev} {kind}"], 10)
        print(
            f"| {key} | {np.median(ts) * 1e3:.2f} | {np.percentile(ts, 10) * 1e3:.2f} | "
            f"{np.percentile(ts, 10) / base:.3f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
