"""Issue #16 item 18: two 10,000-object detection messages in an 8 s log took 26.5 s and
3.1 GB peak RSS (association costs of detections x tracks); now a frame keeps its 1,000
highest-scored detections and the run warns naming the topic and the count."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import replaylogs as rl
from mcap.writer import Writer

from replay.msgs import msgdef_text, ros2_typestore

DET = "/perception/object_recognition/detection/objects"
ROOT = Path(__file__).resolve().parents[2]
_MEASURE = """
import json, resource, sys, time
from replay.cli import main
t = time.perf_counter()
code = main(["run", sys.argv[1], "-o", sys.argv[2], "--model", "cv"])
print(json.dumps({"code": code, "wall_s": time.perf_counter() - t,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _crowded(path: Path, n: int) -> Path:
    """The synthetic 8 s log with two detection messages of ``n`` objects each."""
    store = ros2_typestore()
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        ids: dict[str, int] = {}
        k = -1
        for topic, typ, t_ns, msg in rl.messages(rl.LogSpec(duration_s=8.0, agents=3)):
            if topic not in ids:
                sid = w.register_schema(typ, "ros2msg", msgdef_text(typ, 2).encode())
                ids[topic] = w.register_channel(topic, "cdr", sid)
            if topic == DET:
                k += 1
                if k in (30, 31):
                    objs = []
                    for i in range(n):
                        o = copy.deepcopy(msg.objects[0])
                        pos = o.kinematics.pose_with_covariance.pose.position
                        pos.x, pos.y = float((i * 37) % 200 - 100), float((i * 91) % 200 - 100)
                        o.existence_probability = 0.5 + 0.5 * ((i * 7919) % n) / n
                        objs.append(o)
                    msg.objects = objs
            w.add_message(ids[topic], t_ns, bytes(store.serialize_cdr(msg, typ)), t_ns)
        w.finish()
    return path


def test_two_10000_object_messages_run_in_bounded_time_and_memory(tmp_path: Path) -> None:
    log = _crowded(tmp_path / "crowded.mcap", 10_000)
    proc = subprocess.run(
        [sys.executable, "-c", _MEASURE, str(log), str(tmp_path / "o.mcap")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    err = " ".join(proc.stderr.split())
    assert got["code"] == 0, err
    assert got["wall_s"] < 60 and got["peak_mb"] < 1500, got
    assert f"{DET}: 2 messages held more than 1000 usable detections" in err
    assert "18000 others left out" in err
