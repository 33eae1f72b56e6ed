"""Issue #16: what the exit-0 runs of a fuzz campaign that warned of nothing had lost.

For every case of a ``bench/fuzz.py --jsonl`` record file that exited 0 without a warning
(families flip, chunk, record, message), the damaged input is made again from its seed
(the same draws as :func:`fuzz.one_case`) and compared with the undamaged seed log on the
topics ``replay run`` reads (detections, ego odometry, TF, keypoints, ground truth):

* ``intact``: every message of those topics reads back with the same log time and bytes
  (the damage hit bytes the run never uses: other topics, padding, index records);
* ``reordered``: the same bytes, some at another log time (the run reads each at its
  header stamp: nothing lost);
* ``altered``: some payload bytes differ, every message still decodes (a value changed
  in place: a ROS 1 bag has no checksum to see it by; in family ``message`` the harness
  rewrites the damaged payloads with fresh MCAP CRCs, as a faulty recorder would);
* ``lost``: a message of those topics is missing from what the mcap library or rosbags
  reads back: a silent loss (the finding this script looks for).

Run::

    .venv/bin/python bench/fuzz_silent.py CASES.jsonl --seed 41 --out /tmp/fz41
"""

from __future__ import annotations

import argparse
import json
import random
import sys
from collections import Counter
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fuzz  # the same mutations

READ = (
    "/perception/object_recognition/detection/objects",
    "/localization/kinematic_state",
    "/tf",
    "/tf_static",
    "/perception/object_recognition/detection/keypoints",
    "/ground_truth/objects",
    "/odom",
)
"""Topics of the seed logs that ``replay run`` reads (``/odom``: the ROS 1 seed's ego)."""


def _mcap_messages(path: Path) -> Counter[tuple[str, int, bytes]]:
    from mcap.reader import make_reader

    got: Counter[tuple[str, int, bytes]] = Counter()
    try:
        with path.open("rb") as f:
            for _, ch, msg in make_reader(f).iter_messages():
                got[(ch.topic, msg.log_time, bytes(msg.data))] += 1
    except Exception:  # read up to the damage
        pass
    return got


def _bag_messages(path: Path) -> Counter[tuple[str, int, bytes]]:
    from rosbags.rosbag1 import Reader

    got: Counter[tuple[str, int, bytes]] = Counter()
    try:
        with Reader(path) as r:
            for conn, t, data in r.messages():
                got[(conn.topic, t, bytes(data))] += 1
    except Exception:
        pass
    return got


def messages(path: Path) -> Counter[tuple[str, int, bytes]]:
    """(topic, log time, payload) of what the libraries read of ``path``, read topics only."""
    got = _bag_messages(path) if path.suffix == ".bag" else _mcap_messages(path)
    return Counter({k: n for k, n in got.items() if k[0] in READ})


def remake(rec: dict[str, Any], seed: int, seeds: dict[str, Path], work: Path) -> Path:
    """The damaged input of case ``rec`` (the draws of :func:`fuzz.one_case`)."""
    i, fam, model = rec["i"], rec["fam"], rec["model"]
    rng = random.Random(f"{seed}:{i}:{fam}:{model}")
    name = rng.choice(sorted(seeds))
    if fam in ("chunk", "record", "message", "view"):
        name = rng.choice(["plain.mcap", "zstd.mcap"])
    src = seeds[name]
    rng.random()  # --record-copy or not
    inp = work / f"c{i}{src.suffix}"
    if fam == "message":
        fuzz.message(src, inp, rng)
    else:
        mutate = {
            "flip": fuzz.flip,
            "truncate": fuzz.truncate,
            "chunk": fuzz.chunk,
            "record": fuzz.record,
        }[fam]
        inp.write_bytes(mutate(src.read_bytes(), rng))
    return inp


def classify(src: Path, damaged: Path) -> str:
    """``intact``, ``reordered``, ``altered`` or ``lost`` (see the module doc)."""
    want, got = messages(src), messages(damaged)
    if want == got:
        return "intact"
    strip = Counter({(t, d): 0 for t, _, d in want})
    a, b = strip.copy(), strip.copy()
    for (t, _, d), n in want.items():
        a[(t, d)] += n
    for (t, _, d), n in got.items():
        b[(t, d)] += n
    if a == b:
        return "reordered"
    per_topic_want = Counter(t for (t, _, _), n in want.items() for _ in range(n))
    per_topic_got = Counter(t for (t, _, _), n in got.items() for _ in range(n))
    return "altered" if per_topic_got >= per_topic_want else "lost"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("jsonl", type=Path)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--out", type=Path, required=True, help="the campaign's --out (its seeds)")
    ns = ap.parse_args()
    seeds = {n: ns.out / n for n in ("plain.mcap", "zstd.mcap", "ros1.bag")}
    work = ns.out / "silent"
    work.mkdir(exist_ok=True)
    table: Counter[tuple[str, str]] = Counter()
    lost = []
    for line in ns.jsonl.read_text().splitlines():
        rec = json.loads(line)
        if (
            rec.get("code") != 0
            or rec.get("warned")
            or rec["fam"] not in ("flip", "chunk", "record", "message")
        ):
            continue
        damaged = remake(rec, ns.seed, seeds, work)
        rng = random.Random(f"{ns.seed}:{rec['i']}:{rec['fam']}:{rec['model']}")
        name = rng.choice(sorted(seeds))
        if rec["fam"] in ("chunk", "record", "message"):
            name = rng.choice(["plain.mcap", "zstd.mcap"])
        kind = classify(seeds[name], damaged)
        table[(rec["fam"], f"{kind} ({seeds[name].suffix})")] += 1
        if kind == "lost":
            lost.append((rec["i"], rec["fam"], rec["model"], rec.get("damage")))
        damaged.unlink()
    for (fam, kind), n in sorted(table.items()):
        print(f"{fam:<9}{kind:<24}{n:>6}")
    for case in lost:
        print("lost:", *case)
    return 1 if lost else 0


if __name__ == "__main__":
    sys.exit(main())
