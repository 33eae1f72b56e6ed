"""Fuzz campaign (issue #16): nothing lost, nothing silent, no traceback.

Each case damages a seed log (or its environment), runs the command line on it and
checks what the README promises:

* the input is never modified (SHA-256 before and after);
* the exit code is one of 0, 1, 2 (130 for SIGINT) and no exception escapes ``main``
  (a "traceback");
* after exit 2 / 130 no output and no temporary file is left;
* every output of exit 0/1 reads with the mcap library (``validate_crcs=True``) and,
  for ROS 2-profile outputs, with rosbags;
* no child process outlives its case (an orphan); a case running past ``--timeout``
  is a hang (its worker is killed and the campaign goes on).

Families (``--families``, numbered as in the summary table):

1. ``flip``      random bytes of the file flipped
2. ``truncate``  the file cut at a random offset
3. ``chunk``     a chunk's header field (CRC, sizes, compression) damaged
4. ``record``    a record's length field made huge
5. ``message``   messages garbled, cut, given NaN, log time 0, ``nanosec >= 1e9``, doubled
6. ``view``      ``replay view --save`` of a damaged augmented output
7. ``fs``        file-system faults: FIFO input, output onto the input, missing output
                 directory, output that is a directory, the same file twice, an output
                 as input, an unreadable file
8. ``signal``    SIGINT / SIGTERM / SIGKILL to ``replay run`` or ``replay score`` (a
                 subprocess) at a random moment; the next run must leave no stale file
                 and no worker may survive

Families 1-7 run in process (a worker process of this script runs cases one after
another; a watchdog in the parent kills it on a hang and starts the next case in a new
one); family 8 runs the command line as a subprocess. Every case is seeded: the same
``--seed`` gives the same cases.

    python bench/fuzz.py --cases 300 --seed 1                   # all families, cv
    python bench/fuzz.py --cases 10000 --models cv,silm --out /tmp/fuzz --jsonl cases.jsonl
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import os
import random
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import traceback
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
FAMILIES = ("flip", "truncate", "chunk", "record", "message", "view", "fs", "signal")
IN_PROCESS = FAMILIES[:7]


# ----------------------------------------------------------------------------- seeds
def make_seeds(d: Path) -> dict[str, Path]:
    """Small generated logs: an uncompressed and a zstd MCAP, a ROS 1 bag."""
    from replay.cli import main

    seeds = {"plain.mcap": ["--compression", "none"], "zstd.mcap": [], "ros1.bag": []}
    out = {}
    for name, extra in seeds.items():
        p = d / name
        if not p.exists():
            with _quiet():
                code = main(
                    [
                        "generate",
                        str(p),
                        "--duration-s",
                        "6",
                        "--agents",
                        "4",
                        "--seed",
                        "3",
                        *extra,
                    ]
                )
            assert code == 0, f"generate {name}: {code}"
        out[name] = p
    return out


@contextlib.contextmanager
def _quiet() -> Any:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as e:
        yield e


def _sha(p: Path) -> str:
    if p.is_dir():
        return hashlib.sha256(b"".join(_sha(q).encode() for q in sorted(p.iterdir()))).hexdigest()
    if not p.is_file():
        return "-"
    return hashlib.sha256(p.read_bytes()).hexdigest()


# ----------------------------------------------------------------------------- mutations
def _records(data: bytes, start: int = 8) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of the top-level MCAP records."""
    out, pos = [], start
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if pos + 9 + length > len(data):
            break
        out.append((pos, op, length))
        pos += 9 + length
    return out


def flip(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        i = rng.randrange(8, len(b))
        b[i] ^= 1 << rng.randrange(8) if rng.random() < 0.7 else rng.randrange(1, 256)
    return bytes(b)


def truncate(data: bytes, rng: random.Random) -> bytes:
    return data[: rng.randrange(0, len(data))]


def chunk(data: bytes, rng: random.Random) -> bytes:
    chunks = [r for r in _records(data) if r[1] == 0x06]
    if not chunks:
        return flip(data, rng)
    off = rng.choice(chunks)[0]
    b = bytearray(data)
    field = rng.choice(["start", "end", "usize", "crc", "clen", "rlen", "byte"])
    at = {"start": 9, "end": 17, "usize": 25, "crc": 33, "clen": 37}.get(field)
    if field == "rlen":
        (clen,) = struct.unpack_from("<I", b, off + 37)
        at = 41 + clen
    if field == "byte":
        b[off + rng.randrange(41, min(len(b) - off, 4000))] ^= 0xFF
    elif field in ("crc", "clen"):
        struct.pack_into("<I", b, off + at, rng.choice([0xFFFFFFFF, rng.getrandbits(32)]))
    else:
        struct.pack_into("<Q", b, off + at, rng.choice([2**63, 2**64 - 1, rng.getrandbits(40)]))
    return bytes(b)


def record(data: bytes, rng: random.Random) -> bytes:
    recs = _records(data)
    if not recs:
        return flip(data, rng)
    off = rng.choice(recs)[0]
    b = bytearray(data)
    struct.pack_into("<Q", b, off + 1, rng.choice([2**63, 2**64 - 1, 2**40, len(data)]))
    return bytes(b)


def message(src: Path, dst: Path, rng: random.Random) -> dict[str, int]:
    """Rewrite ``src`` with some messages damaged on the way (see the module doc); returns
    how many messages each damage hit, as ``"op topic": count``."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with src.open("rb") as f, dst.open("wb") as g:
        reader = make_reader(f)
        header = reader.get_header()
        w = Writer(g)
        w.start(profile=header.profile, library="fuzz")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        damage: Counter[str] = Counter()
        p = rng.choice([0.02, 0.1, 0.3])
        ops = rng.sample(
            ["garble", "cut", "nan", "time0", "nanosec", "twice", "zero"], rng.randint(1, 3)
        )
        for sc, ch, msg in reader.iter_messages():
            if sc is not None and sc.id not in schemas:
                schemas[sc.id] = w.register_schema(sc.name, sc.encoding, sc.data)
            if ch.id not in channels:
                channels[ch.id] = w.register_channel(
                    ch.topic, ch.message_encoding, schemas.get(ch.schema_id, 0), ch.metadata
                )
            data, log_ns, n = bytearray(msg.data), msg.log_time, 1
            if rng.random() < p and len(data) > 16:
                op = rng.choice(ops)
                damage[f"{op} {ch.topic}"] += 1
                if op == "garble":
                    i = rng.randrange(4, len(data))
                    data[i : i + 8] = rng.randbytes(min(8, len(data) - i))
                elif op == "cut":
                    data = data[: rng.randrange(0, len(data))]
                elif op == "nan":
                    for _ in range(rng.randint(1, 4)):
                        i = 4 + 8 * rng.randrange((len(data) - 12) // 8)
                        struct.pack_into("<d", data, i, rng.choice([float("nan"), float("inf")]))
                elif op == "time0":
                    log_ns = 0
                elif op == "nanosec":
                    struct.pack_into("<I", data, 8, rng.choice([1_000_000_000, 0xFFFFFFFF]))
                elif op == "twice":
                    n = 2
                elif op == "zero":
                    data = bytearray(len(data))
            for _ in range(n):
                w.add_message(channels[ch.id], log_ns, bytes(data), msg.publish_time, msg.sequence)
        w.finish()
    return dict(damage)


# ----------------------------------------------------------------------------- checks
def _children() -> set[int]:
    me, out = os.getpid(), set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == me and fields[0] != "Z":
                out.add(int(d.name))
    return out


def valid_output(out: Path) -> str:
    """ "" when the mcap library (CRCs checked) and, for ROS 2, rosbags read it all."""
    from mcap.reader import make_reader

    try:
        with out.open("rb") as f:
            reader = make_reader(f, validate_crcs=True)
            profile = reader.get_header().profile
            for _ in reader.iter_messages():
                pass
    except Exception as err:  # any failure is the finding
        return f"mcap: {type(err).__name__}: {err}"[:300]
    if profile == "ros2":
        from rosbags.highlevel import AnyReader

        from replay.msgs import ros2_typestore

        try:
            with AnyReader([out], default_typestore=ros2_typestore()) as r:
                for _ in r.messages():
                    pass
        except Exception as err:
            return f"rosbags: {type(err).__name__}: {err}"[:300]
    return ""


VIEW_UNREAD = ("/perception/object_recognition/detection/objects", "/tf", "/tf_static")
"""Topics of the seed logs that ``replay view`` does not read (its ego is the odometry):
their loss is not its loss."""


def _messages(blob: bytes) -> Counter[tuple[str, int, bytes]] | None:
    """(topic, log time, payload) of every message the mcap library reads (CRCs not
    checked), or None when it reads none."""
    from mcap.reader import make_reader

    got: Counter[tuple[str, int, bytes]] = Counter()
    with contextlib.suppress(Exception):
        for _, ch, msg in make_reader(io.BytesIO(blob)).iter_messages():
            got[(ch.topic, msg.log_time, bytes(msg.data))] += 1
    return got or None


def view_losses(original: bytes, damaged: bytes) -> str:
    """What of ``original`` that the viewer reads is not in ``damaged`` ("" when nothing),
    as "topic: count": an exit-0 view of it must have warned. Messages are compared by log
    time and payload (a channel renamed by the damage still gives the viewer its data)."""
    before, after = _messages(original), _messages(damaged)
    if before is None:
        return ""
    got = Counter({(t, d): n for (_, t, d), n in (after or Counter()).items()})  # any topic name
    lost = Counter({(t, d): n for (_, t, d), n in before.items()}) - got
    topic = {(t, d): name for name, t, d in before}
    per: Counter[str] = Counter()
    for k, n in lost.items():
        if topic[k] not in VIEW_UNREAD:
            per[topic[k]] += n
    return ", ".join(f"{t}: {n}" for t, n in sorted(per.items()))


def run_cli(argv: list[str]) -> tuple[int | None, str, str]:
    """(exit code, escaped exception with its traceback or "", stderr and the run's
    JSON warnings)."""
    from replay.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()) as err:
        try:
            code = main(argv)
        except SystemExit as e:  # argparse
            code = e.code if isinstance(e.code, int) else 2
        except BaseException as e:  # a traceback is the finding
            return None, "".join(traceback.format_exception(e))[-1500:], err.getvalue()
    text = err.getvalue()
    with contextlib.suppress(ValueError, AttributeError):
        text += "".join(f"\nwarning: {w}" for w in json.loads(out.getvalue())["warnings"])
    return code, "", text


def one_case(
    i: int, seed: int, fam: str, model: str, seeds: dict[str, Path], work: Path
) -> dict[str, Any]:
    """Run case ``i`` of family ``fam``; returns its record (``bad``: what broke)."""
    rng = random.Random(f"{seed}:{i}:{fam}:{model}")
    d = work / f"c{i}"
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    seed_name = rng.choice(sorted(seeds))
    if fam in ("chunk", "record", "message", "view"):
        seed_name = rng.choice(["plain.mcap", "zstd.mcap"])
    src = seeds[seed_name]
    inp = d / ("in" + src.suffix)
    out = d / "out.silm.mcap"
    argv = ["run", str(inp), "-o", str(out), "--model", model, "--no-progress", "--json"]
    if rng.random() < 0.3:
        argv.append("--record-copy")
    if src.suffix == ".bag":
        argv += ["--class-map", "1=car,2=pedestrian,3=cyclist"]
    note = ""
    damage: dict[str, int] = {}
    original = b""
    if fam in ("flip", "truncate", "chunk", "record"):
        inp.write_bytes(
            {"flip": flip, "truncate": truncate, "chunk": chunk, "record": record}[fam](
                src.read_bytes(), rng
            )
        )
    elif fam == "message":
        damage = message(src, inp, rng)
    elif fam == "view":
        shutil.copy(src, inp)
        code, tb, _ = run_cli(argv)
        if code != 0:
            return {"bad": [f"seed run failed: {code} {tb[-300:]}"], "code": code}
        damaged = d / "damaged.silm.mcap"
        data = out.read_bytes()
        original = data
        damaged.write_bytes(flip(data, rng) if rng.random() < 0.5 else truncate(data, rng))
        out.unlink()
        inp, out = damaged, d / "v.rrd"
        argv = ["view", str(damaged), "--save", str(out)]
    elif fam == "fs":
        shutil.copy(src, inp)
        note = rng.choice(
            ["fifo", "onto-input", "no-dir", "dir", "twice", "augmented", "dot-input"]
        )
        if note == "fifo":
            inp.unlink()
            os.mkfifo(inp)
        elif note in ("onto-input", "dot-input"):
            argv[argv.index(str(out))] = str(inp if note == "onto-input" else d / "." / inp.name)
            argv.append("--force")
            out = inp
        elif note == "no-dir":
            out = d / "missing" / "o.mcap"
            argv[argv.index("-o") + 1] = str(out)
        elif note == "dir":
            (d / "isdir.mcap").mkdir()
            out = d / "isdir.mcap"
            argv[argv.index("-o") + 1] = str(out)
            argv.append("--force")
        elif note == "twice":
            argv.insert(2, str(inp))
        elif note == "augmented":
            aug = d / "aug.silm.mcap"
            run_cli(["run", str(inp), "-o", str(aug), "--model", "cv", *argv[6:]])
            argv[1] = str(aug)
            inp = aug
    before = _sha(inp) if not inp.is_fifo() else "fifo"
    kids_before = _children()
    t0 = time.perf_counter()
    code, tb, err = run_cli(argv)
    wall = time.perf_counter() - t0
    bad: list[str] = []
    if tb:
        bad.append("traceback: " + tb.strip().splitlines()[-1])
    if not inp.is_fifo() and _sha(inp) != before:
        bad.append("input modified")
    if code not in (0, 1, 2) and not tb:
        bad.append(f"exit {code}")
    temps = [q.name for q in d.rglob(".*.tmp")]
    is_output = out != inp and out.is_file()
    if code not in (0, 1) and (is_output or temps):
        bad.append(f"partial output after exit {code}: {temps or out.name}")
    if code in (0, 1) and fam != "view":
        if not is_output:
            bad.append("exit 0/1 without output")
        else:
            why = valid_output(out)
            if why:
                bad.append("invalid output: " + why)
    if fam == "view" and code == 0 and "warning" not in err:
        lost = view_losses(original, damaged.read_bytes())
        if lost:
            bad.append(f"silent loss: {lost}")
    time.sleep(0.01)
    orphans = _children() - kids_before
    if orphans:
        bad.append(f"orphans: {sorted(orphans)}")
    shutil.rmtree(d, ignore_errors=True)
    return {
        "code": code,
        "bad": bad,
        "wall_s": round(wall, 3),
        "note": note,
        "seed_log": seed_name,
        "warned": "warning" in err,
        "err": err[-300:],
        "damage": damage,
    }


# ----------------------------------------------------------------------------- signals
def signal_case(
    i: int, seed: int, model: str, seeds: dict[str, Path], work: Path
) -> dict[str, Any]:
    """Family 8: a signal to ``replay run`` or ``replay score`` at a random moment."""
    rng = random.Random(f"{seed}:{i}:signal:{model}")
    d = work / f"s{i}"
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    sig = rng.choice([signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
    score = rng.random() < 0.3
    env = {**os.environ, "TMPDIR": str(d)}
    inp = d / "in.mcap"
    shutil.copy(seeds["zstd.mcap"], inp)
    if score:
        (d / "archive").mkdir()
        for k in range(3):
            shutil.copy(seeds["zstd.mcap"], d / "archive" / f"log{k}.mcap")
        args = ["score", str(d / "archive"), "-o", str(d / "res"), "--model", model, "--no-report"]
    else:
        args = ["run", str(inp), "-o", str(d / "out.silm.mcap"), "--model", model]
    cmd = [sys.executable, "-c", "from replay.cli import entry; entry()", *args]
    before = _sha(inp)
    proc = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    time.sleep(rng.uniform(0.05, 6.0 if score else 3.0))
    kids = _kids_of(proc.pid)
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        return {"code": None, "bad": ["hang after signal"], "note": f"{sig.name}"}
    code = proc.returncode
    bad = []
    if "Traceback" in err:
        bad.append("traceback: " + err.strip().splitlines()[-1])
    ok = {signal.SIGINT: (0, 1, 130), signal.SIGTERM: (0, 1, -15, 143), signal.SIGKILL: (0, 1, -9)}[
        sig
    ]
    if code not in ok:
        bad.append(f"exit {code} after {sig.name}")
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.1)
    if [k for k in kids if _alive(k)]:
        bad.append("orphans: " + str([k for k in kids if _alive(k)]))
        for k in kids:
            with contextlib.suppress(OSError):
                os.kill(k, signal.SIGKILL)
    if _sha(inp) != before:
        bad.append("input modified")
    if code == 130 and not score and list(d.glob("*.silm.mcap")):
        bad.append("partial output after 130")
    # the next run (resume) must finish and leave no stale temporary file
    again = subprocess.run(
        [*cmd, "--force"] if not score else cmd,
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    if again.returncode not in (0, 1):
        bad.append(f"rerun exit {again.returncode}: {again.stderr.strip()[-200:]}")
    stale = [q.name for q in d.rglob(".*.tmp")] + [q.name for q in d.glob("replay-score-*")]
    if stale:
        bad.append(f"stale temporary files: {stale}")
    if score and (d / "res" / "journal.jsonl").exists():
        names = [
            json.loads(x)["name"]
            for x in (d / "res" / "journal.jsonl").read_text().splitlines()
            if x.strip().startswith("{") and x.strip().endswith("}")
        ]
        if len(set(names)) != 3:
            bad.append(f"journal after resume holds {sorted(set(names))}")
    shutil.rmtree(d, ignore_errors=True)
    return {"code": code, "bad": bad, "note": f"{'score' if score else 'run'} {sig.name}"}


def _kids_of(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            with contextlib.suppress(OSError, IndexError, ValueError):
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.add(int(d.name))
    # their children too (a run's prediction worker under a score worker)
    return out | {g for k in list(out) for g in _kids_of_flat(k)}


def _kids_of_flat(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            with contextlib.suppress(OSError, IndexError, ValueError):
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


# ----------------------------------------------------------------------------- driver
def plan(n: int, families: list[str], models: list[str]) -> list[tuple[int, str, str]]:
    """(case number, family, model) of every case, round robin."""
    return [
        (i, families[i % len(families)], models[(i // len(families)) % len(models)])
        for i in range(n)
    ]


def worker(args: argparse.Namespace) -> None:
    """Run the in-process cases given on stdin (one JSON list a line); report on stdout."""
    work = Path(args.out)
    seeds = make_seeds(work)
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        i, fam, model = json.loads(line)
        try:
            rec = one_case(i, args.seed, fam, model, seeds, work)
        except Exception as err:  # the harness's own failure, recorded
            rec = {"code": None, "bad": [f"harness: {type(err).__name__}: {err}"]}
        print(json.dumps({"i": i, "fam": fam, "model": model, **rec}), flush=True)


class Pool:
    """One worker process of this script, restarted after a hang (the watchdog)."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.proc: subprocess.Popen[str] | None = None

    def start(self) -> None:
        cmd = [
            sys.executable,
            __file__,
            "--worker",
            "--out",
            self.args.out,
            "--seed",
            str(self.args.seed),
        ]
        self.proc = subprocess.Popen(
            cmd,
            cwd=ROOT,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        assert self.proc.stdout is not None
        json.loads(self.proc.stdout.readline() or '{"ready": false}')

    def run(self, case: tuple[int, str, str], timeout: float) -> dict[str, Any]:
        if self.proc is None or self.proc.poll() is not None:
            self.start()
        assert self.proc is not None and self.proc.stdin and self.proc.stdout
        self.proc.stdin.write(json.dumps(list(case)) + "\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        line = self.proc.stdout.readline() if ready else ""
        if not line:
            self.kill()
            i, fam, model = case
            return {
                "i": i,
                "fam": fam,
                "model": model,
                "code": None,
                "bad": ["hang" if not ready else "worker died"],
            }
        out: dict[str, Any] = json.loads(line)
        return out

    def kill(self) -> None:
        if self.proc is not None:
            with contextlib.suppress(OSError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            self.proc = None


def campaign(args: argparse.Namespace) -> list[dict[str, Any]]:
    families = [f for f in args.families.split(",") if f]
    cases = plan(args.cases, families, args.models.split(","))
    work = Path(args.out)
    work.mkdir(parents=True, exist_ok=True)
    pool = Pool(args)
    sink = open(args.jsonl, "a") if args.jsonl else None  # noqa: SIM115
    out = []
    seeds = make_seeds(work) if "signal" in families else {}
    try:
        for case in cases:
            i, fam, model = case
            if fam == "signal":
                rec = {
                    "i": i,
                    "fam": fam,
                    "model": model,
                    **signal_case(i, args.seed, model, seeds, work),
                }
            else:
                rec = pool.run(case, args.timeout)
            out.append(rec)
            if sink is not None:
                sink.write(json.dumps(rec) + "\n")
                sink.flush()
            if rec["bad"] and not args.quiet:
                print(f"case {i} {fam} {model}: {rec['bad']}", file=sys.stderr)
    finally:
        pool.kill()
        if sink is not None:
            sink.close()
    return out


def table(records: list[dict[str, Any]]) -> str:
    """The summary: per family, cases, exit codes and each kind of defect."""
    by: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in records:
        by[r["fam"]].append(r)
    kinds = ("traceback", "hang", "input modified", "partial", "invalid output", "orphans", "other")
    head = (
        f"{'family':<9}{'cases':>6}{'exit0':>6}{'exit1':>6}{'exit2':>6}{'other':>6}"
        + "".join(f"{k.split()[0][:9]:>10}" for k in kinds)
        + f"{'warned0':>8}"
    )
    lines = [head]
    for fam in [f for f in FAMILIES if f in by] + ["all"]:
        rs = records if fam == "all" else by[fam]
        codes = Counter(r.get("code") for r in rs)
        found: Counter[str] = Counter()
        for r in rs:
            for b in r["bad"]:
                k = next((k for k in kinds[:-1] if b.startswith(k) or k in b), "other")
                found[k] += 1
        warned = sum(1 for r in rs if r.get("code") == 0 and r.get("warned"))
        other = len(rs) - codes[0] - codes[1] - codes[2]
        lines.append(
            f"{fam:<9}{len(rs):>6}{codes[0]:>6}{codes[1]:>6}{codes[2]:>6}{other:>6}"
            + "".join(f"{found[k]:>10}" for k in kinds)
            + f"{warned:>8}"
        )
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--models", default="cv", help="cv, silm or cv,silm")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds before a case hangs")
    ap.add_argument("--out", default=str(Path(tempfile.gettempdir()) / "replay-fuzz"))
    ap.add_argument("--jsonl", default="", help="append each case's record to this file")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    if args.worker:
        worker(args)
        return 0
    t0 = time.perf_counter()
    records = campaign(args)
    print(table(records))
    defects = sum(1 for r in records if r["bad"])
    print(
        f"{len(records)} cases, {defects} with a defect, {time.perf_counter() - t0:.0f} s "
        f"(seed {args.seed}, models {args.models})"
    )
    return 1 if defects else 0


if __name__ == "__main__":
    sys.exit(main())
