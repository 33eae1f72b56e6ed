"""Direct CDR readers: a run of equal objects read at once equals the object-by-object walk
(and the generic rosbags decoding), and anything else falls back to the walk."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest

from replay.decode import cdr, cdr_keypoints, cdr_readers
from replay.decode.ground_truth import GtColumns, gt_tracked_objects
from replay.decode.keypoints import keypoints_array
from replay.decode.objects import DecodeContext, detected_objects, tracked_objects
from replay.encode.builder import Builder
from replay.msgs import ros2_typestore
from tracking.ingest import DetectionColumns

STORE = ros2_typestore()
B = Builder(STORE)
AW = "autoware_perception_msgs/msg/"
FRAMES = {"map": 1, "odom": 0, "base_link": 1, "": 1, "velodyne_top": 0}
"""Frame ids → objects walked one by one in a uniform message: object 0 starts 4 bytes past a
multiple of 8 (unlike the rest, so it is walked) after a frame id of 0-3 or 8-11 characters."""
WALKERS = ((cdr_readers, "_walk_object"), (cdr_readers, "_gt_object"), (cdr_keypoints, "_kp_entry"))


def _xyz(values: Any, names: str = "xyz") -> dict[str, float]:
    return {n: float(v) for n, v in zip(names, values, strict=True)}


def _obj(
    rng: np.random.Generator,
    tracked: bool,
    uuid: int,
    *,
    classes: int = 1,
    footprint: int = 0,
    twist: bool = True,
    prob: float | None = None,
    foot_x: float = 0.0,
) -> Any:
    """A (tracked) object with a random pose (any unit quaternion) and covariances."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    pose = B.new(
        "geometry_msgs/msg/Pose",
        position=B.new("geometry_msgs/msg/Point", **_xyz(rng.normal(0, 30, 3))),
        orientation=B.new("geometry_msgs/msg/Quaternion", **_xyz(q, "xyzw")),
    )
    pwc = B.new("geometry_msgs/msg/PoseWithCovariance", pose=pose, covariance=rng.normal(size=36))
    lin = B.new("geometry_msgs/msg/Vector3", x=rng.normal(), y=rng.normal(), z=0.0)
    twc = B.new(
        "geometry_msgs/msg/TwistWithCovariance",
        covariance=rng.normal(size=36),
        twist=B.new("geometry_msgs/msg/Twist", linear=lin),
    )
    cls = [
        B.new(
            f"{AW}ObjectClassification",
            label=int(rng.integers(0, 10)),
            probability=float(rng.uniform(0, 1)) if prob is None else prob,
        )
        for _ in range(classes)
    ]
    pts = [B.new("geometry_msgs/msg/Point32", x=foot_x + i, y=1.0, z=0.0) for i in range(footprint)]
    dims = B.new("geometry_msgs/msg/Vector3", **_xyz(rng.uniform(0.2, 9, 3)))
    shape = B.new(
        f"{AW}Shape",
        type=2 if footprint else 0,
        dimensions=dims,
        footprint=B.new("geometry_msgs/msg/Polygon", points=pts),
    )
    if tracked:
        kin = B.new(
            f"{AW}TrackedObjectKinematics",
            pose_with_covariance=pwc,
            twist_with_covariance=twc,
            orientation_availability=2,
        )
        oid = B.new(
            "unique_identifier_msgs/msg/UUID",
            uuid=np.frombuffer(uuid.to_bytes(16, "little"), np.uint8).copy(),
        )
        return B.new(
            f"{AW}TrackedObject",
            object_id=oid,
            existence_probability=0.9,
            classification=cls,
            kinematics=kin,
            shape=shape,
        )
    kin = B.new(
        f"{AW}DetectedObjectKinematics",
        pose_with_covariance=pwc,
        twist_with_covariance=twc,
        has_twist=twist,
    )
    return B.new(
        f"{AW}DetectedObject",
        existence_probability=float(rng.uniform(0, 1)),
        classification=cls,
        kinematics=kin,
        shape=shape,
    )


def _objects(objs: list[Any], tracked: bool, frame: str = "base_link") -> bytes:
    hdr = B.new(
        "std_msgs/msg/Header",
        stamp=B.new("builtin_interfaces/msg/Time", sec=7, nanosec=9),
        frame_id=frame,
    )
    name = f"{AW}{'Tracked' if tracked else 'Detected'}Objects"
    return bytes(STORE.serialize_cdr(B.new(name, header=hdr, objects=objs), name))


def _uniform(n: int, tracked: bool, frame: str, seed: int = 0, **kw: Any) -> bytes:
    rng = np.random.default_rng(seed)
    # UUIDs repeat within the message and across messages: ids numbered in order of sight
    return _objects([_obj(rng, tracked, (i * 7) % 11, **kw) for i in range(n)], tracked, frame)


@contextmanager
def _walk_only() -> Iterator[None]:
    """The readers as they were: every object walked."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cdr_readers, "_object_run", lambda *a: None)
        mp.setattr(cdr_keypoints, "_kp_run", lambda *a: None)
        yield


def _counted(fn: Callable[..., Any], calls: list[str]) -> Callable[..., Any]:
    def counted(*args: Any) -> Any:
        calls.append(fn.__name__)
        return fn(*args)

    return counted


def _walked(fn: Callable[[bytes, DecodeContext], Any], data: bytes) -> int:
    """How many items ``fn`` walks one by one in ``data``."""
    calls: list[str] = []
    with pytest.MonkeyPatch.context() as mp:
        for module, name in WALKERS:
            mp.setattr(module, name, _counted(getattr(module, name), calls))
        fn(data, DecodeContext("/x"))
    return len(calls)


def _key(value: Any) -> Any:
    """A value with its arrays as (dtype, shape, C order, bytes), for exact comparison."""
    if isinstance(value, np.ndarray):
        return value.dtype.str, value.shape, value.flags.c_contiguous, value.tobytes()
    if isinstance(value, DetectionColumns):
        return (
            value.t_ns,
            value.frame_ids,
            _key(value.vals),
            value.vals.flags.writeable,
            value.classes,
            value.keypoints,
            value.track_ids,
            value.labels,
            None if value.scores is None else _key(value.scores),
        )
    if isinstance(value, GtColumns):
        return value.t_ns, value.frame_id, value.keys, value.classes, _key(value.xy)
    if hasattr(value, "by_index"):  # KeypointsSet
        return (
            value.t_ns,
            value.frame_id,
            value.detections_topic,
            [(i, _key(k.xyz_m), _key(k.confidence), k.derived) for i, k in value.by_index.items()],
        )
    return value


def _outcome(fn: Callable[[bytes, DecodeContext], Any], data: bytes, ctx: DecodeContext) -> Any:
    try:
        return "ok", _key(fn(data, ctx)), list(ctx.uuids.ids.items())
    except Exception as err:  # the pipeline counts these; the same error must come
        return type(err), str(err), list(ctx.uuids.ids.items())


def _same_as_walk(fn: Callable[[bytes, DecodeContext], Any], data: bytes, ids: int = 0) -> Any:
    """``fn`` on ``data`` equals the walk (value or error, and the UUID table after it)."""
    got = _outcome(fn, data, DecodeContext("/x", uuids=_ids(ids)))
    with _walk_only():
        assert got == _outcome(fn, data, DecodeContext("/x", uuids=_ids(ids)))
    return got


def _ids(n: int) -> Any:
    ctx = DecodeContext("/x")
    for i in range(n):  # ids already given to UUIDs 3, 4, … by earlier messages
        ctx.uuids.ids[(i + 3).to_bytes(16, "little")] = i + 1
    return ctx.uuids


COLUMNS = (cdr_readers.detected_objects_columns, cdr_readers.tracked_objects_columns)


@pytest.fixture(params=[cdr.MIN_RUN, 1], ids=["min_run", "runs_of_one"])
def min_run(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> int:
    """Runs as short as the readers take them, and as short as they can be."""
    monkeypatch.setattr(cdr, "MIN_RUN", request.param)
    return int(request.param)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("tracked", [False, True])
def test_uniform_objects_are_read_as_one_run(frame: str, tracked: bool) -> None:
    name = f"{AW}{'Tracked' if tracked else 'Detected'}Objects"
    for footprint in (0, 3):
        data = _uniform(23, tracked, frame, footprint=footprint)
        assert _same_as_walk(COLUMNS[tracked], data, ids=2)[0] == "ok"
        assert _walked(COLUMNS[tracked], data) == FRAMES[frame]
        msg = STORE.deserialize_cdr(data, name)  # float32 fields as the reader sees them
        generic = (tracked_objects if tracked else detected_objects)(msg, DecodeContext("/x"))
        cols = COLUMNS[tracked](data, DecodeContext("/x"))
        assert _key(cols) == _key(DetectionColumns.of(generic))
        if tracked:
            gt = _same_as_walk(cdr_readers.gt_tracked_objects, data)
            assert _walked(cdr_readers.gt_tracked_objects, data) == FRAMES[frame]
            assert gt[1] == _key(GtColumns.of(gt_tracked_objects(msg, DecodeContext("/x"))))


@pytest.mark.parametrize("tracked", [False, True])
def test_mixed_objects_fall_back_to_the_walk(tracked: bool) -> None:
    """Two classifications, none, a footprint with points, has_twist false, negative or NaN
    probabilities (UNKNOWN): at the first, a middle and the last object."""
    readers = [COLUMNS[tracked]] + ([cdr_readers.gt_tracked_objects] if tracked else [])
    odd: list[dict[str, Any]] = [
        {"classes": 2},
        {"classes": 0},
        {"footprint": 4},
        {"twist": False},
        {"prob": -0.5},
        {"prob": math.nan},
        {"classes": 3, "prob": -2.0},
    ]
    for i, kw in enumerate(odd):
        for where in (0, 1, 9, 19):
            rng = np.random.default_rng(i)
            objs = [_obj(rng, tracked, k % 6, **(kw if k == where else {})) for k in range(20)]
            for frame in ("map", "odom"):
                data = _objects(objs, tracked, frame)
                for fn in readers:
                    assert _same_as_walk(fn, data, ids=1)[0] == "ok"


def test_lengths_that_match_at_a_wrong_stride_do_not_fool_the_check(min_run: int) -> None:
    """Object 0 starts 4 bytes past a multiple of 8, so it is 4 bytes longer than object 1
    (the pose's padding). Were a run taken from object 0, object 1's footprint length would
    be read where its first point lies: made equal here (a point x of float32 bits 1), with
    trailing bytes enough for the message length to fit that stride too."""
    x_bits_1 = float(np.frombuffer(np.uint32(1).tobytes(), np.float32)[0])
    for tracked in (False, True):
        rng = np.random.default_rng(5)
        objs = [_obj(rng, tracked, k, footprint=1, foot_x=x_bits_1) for k in range(2)]
        data = _objects(objs, tracked, "map") + bytes(40)
        got = _same_as_walk(COLUMNS[tracked], data)
        name = f"{AW}{'Tracked' if tracked else 'Detected'}Objects"
        msg = STORE.deserialize_cdr(data[:-40], name)
        generic = (tracked_objects if tracked else detected_objects)(msg, DecodeContext("/x"))
        assert got[1] == _key(DetectionColumns.of(generic))
        if tracked:
            gt = _same_as_walk(cdr_readers.gt_tracked_objects, data)
            assert gt[1] == _key(GtColumns.of(gt_tracked_objects(msg, DecodeContext("/x"))))


def test_zero_one_and_a_few_objects(min_run: int) -> None:
    for tracked in (False, True):
        for n in range(8):
            for frame in ("map", "odom"):
                data = _uniform(n, tracked, frame)
                got = _same_as_walk(COLUMNS[tracked], data)
                walks = n if n < min_run else FRAMES[frame] if n > min_run else n * FRAMES[frame]
                assert _walked(COLUMNS[tracked], data) == walks
                assert got[1][2][1] == (n, 7)  # vals [M, 7]
                if tracked:
                    gt = _same_as_walk(cdr_readers.gt_tracked_objects, data)
                    assert len(gt[1][2]) == n  # keys


def test_truncated_or_padded_messages_fail_or_read_as_before(min_run: int) -> None:
    for tracked in (False, True):
        readers = [COLUMNS[tracked]] + ([cdr_readers.gt_tracked_objects] if tracked else [])
        for frame in ("map", "odom"):
            data = _uniform(min_run + 1, tracked, frame)
            for fn in readers:
                for cut in range(len(data)):
                    assert _same_as_walk(fn, data[:cut], ids=1)[0] != "ok"
                assert _same_as_walk(fn, data + bytes(11))[0] == "ok"


NINE = float(np.frombuffer(np.array([9, 0x40000000], np.uint32).tobytes(), np.float64)[0])
"""A float64 whose first 4 bytes read 9 as a u32."""


def _keypoints(
    n: int,
    topic: str,
    frame: str = "base_link",
    seed: int = 0,
    odd: dict[int, tuple[int, int]] | None = None,
) -> bytes:
    """``n`` agents of 9 points (``odd``: index → (points, confidences) counts instead; a
    10th point's x reads 9 where a 9-point agent has its confidence length)."""
    rng = np.random.default_rng(seed)
    agents = []
    for i in range(n):
        n_pts, n_conf = (odd or {}).get(i, (9, 9))
        pts = [B.new("geometry_msgs/msg/Point", **_xyz(rng.normal(0, 20, 3))) for _ in range(n_pts)]
        if n_pts > 9:
            pts[9] = B.new("geometry_msgs/msg/Point", x=NINE, y=0.0, z=0.0)
        agents.append(
            B.new(
                "silm_msgs/msg/AgentKeypoints",
                detection_index=(i * 5) % 13,
                category=i % 4,
                points=pts,
                derived=bool(i % 3),
                confidence=rng.uniform(0, 1, n_conf).astype(np.float32),
            )
        )
    hdr = B.new(
        "std_msgs/msg/Header",
        stamp=B.new("builtin_interfaces/msg/Time", sec=1, nanosec=2),
        frame_id=frame,
    )
    name = "silm_msgs/msg/KeypointsArray"
    msg = B.new(name, header=hdr, detections_topic=topic, agents=agents)
    return bytes(STORE.serialize_cdr(msg, name))


def _read_only(kps: Any) -> bool:
    return not any(
        k.xyz_m.flags.writeable or k.confidence.flags.writeable for k in kps.by_index.values()
    )


@pytest.mark.parametrize("topic", ["", "/a", "/det", "/detections", "/perception/objects"])
def test_keypoints_run_equals_the_walk_and_generic(topic: str, min_run: int) -> None:
    for n in (0, 1, 2, 6, 7, 20):  # indices repeat from 13 on: the later agent wins, as before
        data = _keypoints(n, topic)
        got = _same_as_walk(cdr_readers.keypoints_array, data)
        # agent 0 is aligned unlike the rest (a run starts after a bool, 1 past a multiple of 8)
        assert _walked(cdr_readers.keypoints_array, data) == (n if n <= min_run else 1)
        ref = keypoints_array(STORE.deserialize_cdr(data, "silm_msgs/msg/KeypointsArray"))
        assert got[1] == _key(ref) and len(got[1][3]) == min(n, 13)
        assert _read_only(cdr_readers.keypoints_array(data, DecodeContext("/k")))


def test_keypoints_of_other_lengths_fall_back_and_truncation_fails_as_before(min_run: int) -> None:
    # {19: (10, 9)}, {19: (9, 11)}: the last agent longer, so the message length fits the run
    odds = (
        {0: (8, 9)},
        {1: (9, 8)},
        {7: (10, 9)},
        {19: (9, 0)},
        {5: (0, 0)},
        {19: (10, 9)},
        {19: (9, 11)},
        {0: (10, 9)},
    )
    for odd in odds:
        for topic in ("/det", "/detections"):
            data = _keypoints(20, topic, odd=odd)
            got = _same_as_walk(cdr_readers.keypoints_array, data)
            ref = keypoints_array(STORE.deserialize_cdr(data, "silm_msgs/msg/KeypointsArray"))
            assert got[1] == _key(ref)
            assert _read_only(cdr_readers.keypoints_array(data, DecodeContext("/k")))
    data = _keypoints(min_run + 2, "/det")
    for cut in range(len(data)):
        assert _same_as_walk(cdr_readers.keypoints_array, data[:cut])[0] != "ok"
    assert _same_as_walk(cdr_readers.keypoints_array, data + bytes(5))[0] == "ok"


def _kp_message(
    rng: np.random.Generator, entries: list[tuple[int, int, int, bool]], frame: str
) -> bytes:
    """A KeypointsArray of ``entries``: (detection index, points, confidences, derived)."""
    agents = [
        B.new(
            "silm_msgs/msg/AgentKeypoints",
            detection_index=i,
            category=int(j % 4),
            points=[
                B.new("geometry_msgs/msg/Point", **_xyz(rng.normal(0, 20, 3))) for _ in range(n_pts)
            ],
            confidence=rng.uniform(0, 1, n_conf).astype(np.float32),
            derived=derived,
        )
        for j, (i, n_pts, n_conf, derived) in enumerate(entries)
    ]
    hdr = B.new(
        "std_msgs/msg/Header",
        stamp=B.new("builtin_interfaces/msg/Time", sec=3, nanosec=100_000_000),
        frame_id=frame,
    )
    name = "silm_msgs/msg/KeypointsArray"
    msg = B.new(name, header=hdr, detections_topic="/det", agents=agents)
    return bytes(STORE.serialize_cdr(msg, name))


@pytest.mark.parametrize("frame", ["", "m", "map", "base", "base_link", "lidar_top"])
def test_keypoints_with_no_points_read_as_the_generic_decoder_reads_them(frame: str) -> None:
    """An entry of no points has no padding before them (where the header's length puts
    the points' length 4 past a multiple of 8, a reader that aligns anyway misreads it)."""
    rng = np.random.default_rng(len(frame))
    for entries in (
        [(0, 0, 0, False)],
        [(0, 0, 9, False)],
        [(2, 0, 3, True), (1, 9, 9, False)],
        [(i, 0 if i % 3 else 9, 9, bool(i % 2)) for i in range(8)],
    ):
        data = _kp_message(rng, entries, frame)
        ref = keypoints_array(STORE.deserialize_cdr(data, "silm_msgs/msg/KeypointsArray"))
        got = cdr_readers.keypoints_array(data, DecodeContext("/k"))
        assert _key(got) == _key(ref)


def _random_entries(rng: np.random.Generator, n_det: int) -> list[tuple[int, int, int, bool]]:
    """Entries of varied counts and index patterns: in order (from 0 or 1), reversed, random
    (repeated and out of range), a few of other lengths (the walk) in some messages."""
    count = int(rng.choice([0, 1, 2, 5, 6, 7, 12, 30, 45]))
    how = int(rng.integers(0, 5))
    if how == 0:
        index = list(range(count))
    elif how == 1:
        index = list(range(1, count + 1))
    elif how == 2:
        index = list(range(count))[::-1]
    else:
        index = rng.integers(0, n_det + 4, count).tolist()  # repeats; some past the frame
    odd = rng.uniform() < 0.3
    out = []
    for i in index:
        n_pts, n_conf = 9, 9
        if odd and rng.uniform() < 0.2:
            n_pts, n_conf = [(8, 9), (9, 8), (10, 9), (1, 0), (9, 11), (0, 0), (0, 9)][
                int(rng.integers(0, 7))
            ]
        out.append((int(i), n_pts, n_conf, bool(rng.uniform() < 0.4)))
    return out


def _random_frame(rng: np.random.Generator, n_det: int, frame: str) -> Any:
    """``n_det`` detections at 3.1 s in ``frame``, one in 7 unusable (NaN: left out)."""
    from tracking.types import AgentClass, Detection, DetectionFrame

    dets = []
    for j in range(n_det):
        x, y = rng.normal(0, 30, 2)
        dets.append(
            Detection(
                3_100_000_000,
                frame,
                math.nan if j % 7 == 3 else float(x),
                float(y),
                0.5,
                4.0,
                1.8,
                1.5,
                float(rng.uniform(-3, 3)),
                AgentClass.VEHICLE,
            )
        )
    return DetectionFrame(3_100_000_000, frame, tuple(dets))


def test_keypoint_columns_give_the_tracker_the_rows_of_the_objects(min_run: int) -> None:
    """Random KeypointsArray messages (varied counts, repeated, missing and out-of-range
    indices, entries of other lengths that force the walk, derived flags): the columnar path
    (run columns → ``KeypointBlock`` → ``ingest``) gives ``MapDetections.kp`` to the bit of
    the objects paths (generic decoding onto ``Detection`` objects, and the reader's
    ``Keypoints`` in a list as the columns held them), the same orphan counts and stats; no
    ``Keypoints`` is built for a run on the way."""
    from replay.decode.keypoints import attach_keypoints
    from tracking.config import TrackerConfig
    from tracking.egopose import PoseBuffer
    from tracking.ingest import KeypointBlock, ingest
    from tracking.stats import TrackerStats
    from tracking.types import EgoPose

    rng = np.random.default_rng(8)
    cfg = TrackerConfig()
    poses = PoseBuffer(cfg.pose_tolerance_s, cfg.pose_buffer_s)
    poses.add(EgoPose(3_000_000_000, 10.0, -4.0, 0.3, 0.7))
    poses.add(EgoPose(3_200_000_000, 11.5, -3.0, 0.2, 0.8))
    runs = walks = dups = 0
    for trial in range(120):
        n_det = int(rng.choice([0, 1, 6, 20, 35]))
        frame_id = "map" if trial % 5 == 0 else "base_link"
        entries = _random_entries(rng, n_det)
        data = _kp_message(rng, entries, frame_id)
        frame = _random_frame(rng, n_det, frame_id)
        ref = keypoints_array(STORE.deserialize_cdr(data, "silm_msgs/msg/KeypointsArray"))
        kps = cdr_keypoints.keypoints_array(data, DecodeContext("/k"))
        runs += kps.run is not None
        walks += len(kps.walked) > 1
        dups += len({e[0] for e in entries}) < len(entries)
        joined_f, orphans_f = attach_keypoints(frame, ref)
        as_list: list[Any] = [None] * n_det  # the reader's Keypoints, as the columns held them
        orphans_l = 0
        for i, k in cdr_keypoints.keypoints_array(data, DecodeContext("/k")).by_index.items():
            if 0 <= i < n_det:
                as_list[i] = k
            else:
                orphans_l += 1
        cols = DetectionColumns.of(frame)
        listed = DetectionColumns(
            cols.t_ns, cols.frame_ids, cols.vals.copy(), cols.classes, as_list, cols.track_ids
        )
        joined_c, orphans_c = attach_keypoints(cols, kps)
        assert kps._joined is None  # no per-entry Keypoints on the columnar path
        block = joined_c.keypoints
        assert isinstance(block, KeypointBlock)
        again, _ = attach_keypoints(DetectionColumns.of(frame), kps)  # each frame owns its block
        assert isinstance(again.keypoints, KeypointBlock)
        assert not np.shares_memory(block.rows, again.keypoints.rows)
        assert kps.run is None or not np.shares_memory(block.rows, kps.run.rows)
        assert orphans_c == orphans_f == orphans_l
        got = []
        for value in (joined_f, listed, joined_c):
            stats = TrackerStats()
            out = ingest(value, cfg, poses, stats)
            got.append((out.kp.dtype, out.kp.shape, out.kp.tobytes(), stats))
        assert got[0] == got[1] == got[2]
    assert runs > 30 and walks > 10 and dups > 10  # every case came up
