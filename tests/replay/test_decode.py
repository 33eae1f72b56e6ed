"""Decoders: typestores from log definitions (IDL too), objects, ego/TF, keypoints, roles."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import replaylogs as rl
from rosbags.typesys import get_types_from_msg

from replay.decode.ego import ego_from_odometry
from replay.decode.keypoints import attach_keypoints, keypoints_array
from replay.decode.objects import (
    DecodeContext,
    UnknownClassError,
    detected_objects,
    detection3d_array,
    tracked_objects,
)
from replay.decode.roles import (
    MissingRoleError,
    RoleOverrides,
    TopicNotFoundError,
    find_roles,
    require_roles,
)
from replay.decode.typestore import DecodeError, MessageDecoder, idl_blocks
from replay.encode.builder import Builder
from replay.msgs import new_typestore, ros1_typestore, ros2_typestore
from replay.sources.base import ChannelInfo, RawMessage
from tracking.ingest import _keypoint_rows
from tracking.types import AgentClass, DetectionFrame

SEP = "=" * 80 + "\n"
LEGACY_IDL = (
    SEP + "IDL: legacy_msgs/msg/Reading\n"
    "#ifndef LEGACY_MSGS__MSG__READING_IDL\n#define LEGACY_MSGS__MSG__READING_IDL\n"
    '#include "legacy_msgs/msg/Inner.idl"\n'
    "module legacy_msgs { module msg {\n"
    "  struct Reading { legacy_msgs::msg::Inner inner; double value; };\n"
    "}; };\n#endif\n" + SEP + "IDL: legacy_msgs/msg/Inner\n"
    "#pragma once\nmodule legacy_msgs { module msg {\n  struct Inner { int32 count; };\n}; };\n"
)


def _ch(
    topic: str,
    msgtype: str,
    enc: str = "cdr",
    schema_enc: str = "",
    text: str = "",
    count: int = 10,
    cid: int = 1,
) -> ChannelInfo:
    return ChannelInfo(cid, topic, msgtype, enc, msgtype, schema_enc, text, {}, count)


def test_idl_schema_with_preprocessor_lines_decodes() -> None:
    blocks = idl_blocks(LEGACY_IDL)
    assert len(blocks) == 2 and not any("#" in b for b in blocks)
    ch = _ch("/legacy", "legacy_msgs/msg/Reading", schema_enc="ros2idl", text=LEGACY_IDL)
    dec = MessageDecoder.for_channels([ch])
    assert dec.warnings == []
    ref = new_typestore(2)
    ref.register(get_types_from_msg("int32 count", "legacy_msgs/msg/Inner"))
    ref.register(
        get_types_from_msg("legacy_msgs/Inner inner\nfloat64 value", "legacy_msgs/msg/Reading")
    )
    inner = ref.types["legacy_msgs/msg/Inner"](count=7)
    raw = ref.serialize_cdr(
        ref.types["legacy_msgs/msg/Reading"](inner=inner, value=2.5), "legacy_msgs/msg/Reading"
    )
    msg = dec.decode(RawMessage(ch, 0, 0, bytes(raw)))
    assert msg.inner.count == 7 and msg.value == 2.5  # type: ignore[attr-defined]
    with pytest.raises(DecodeError, match="/legacy"):
        dec.decode(RawMessage(ch, 0, 0, b"\x00\x01"))


def test_log_definition_wins_over_project_definition() -> None:
    text = (
        "std_msgs/Header header\nstring note\n" + SEP + "MSG: std_msgs/Header\n"
        "builtin_interfaces/Time stamp\nstring frame_id\n"
        + SEP
        + "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    )
    ch = _ch("/kp", "silm_msgs/msg/KeypointsArray", schema_enc="ros2msg", text=text)
    dec = MessageDecoder.for_channels([ch])
    fields = [f[0] for f in dec.store(2).fielddefs["silm_msgs/msg/KeypointsArray"][1]]
    assert fields == ["header", "note"]


def _autoware(store_b: Builder, tracked: bool = False) -> object:
    b = store_b
    yaw = math.pi / 2
    pose = b.new(
        "geometry_msgs/msg/Pose",
        position=b.new("geometry_msgs/msg/Point", x=1.0, y=2.0, z=0.5),
        orientation=b.new(
            "geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        ),
    )
    twist = b.new(
        "geometry_msgs/msg/Twist", linear=b.new("geometry_msgs/msg/Vector3", x=3.0, y=0.0, z=0.0)
    )
    kin_t = "TrackedObjectKinematics" if tracked else "DetectedObjectKinematics"
    kin = b.new(
        f"autoware_perception_msgs/msg/{kin_t}",
        pose_with_covariance=b.new("geometry_msgs/msg/PoseWithCovariance", pose=pose),
        twist_with_covariance=b.new("geometry_msgs/msg/TwistWithCovariance", twist=twist),
        has_twist=True,
    )
    cls = [
        b.new("autoware_perception_msgs/msg/ObjectClassification", label=7, probability=0.2),
        b.new("autoware_perception_msgs/msg/ObjectClassification", label=6, probability=0.8),
    ]
    shape = b.new(
        "autoware_perception_msgs/msg/Shape",
        dimensions=b.new("geometry_msgs/msg/Vector3", x=1.8, y=0.6, z=1.6),
    )
    obj_t = "TrackedObject" if tracked else "DetectedObject"
    extra = {
        "object_id": b.new("unique_identifier_msgs/msg/UUID", uuid=np.arange(16, dtype=np.uint8))
    }
    obj = b.new(
        f"autoware_perception_msgs/msg/{obj_t}",
        classification=cls,
        kinematics=kin,
        shape=shape,
        existence_probability=0.7,
        **(extra if tracked else {}),
    )
    hdr = b.new(
        "std_msgs/msg/Header",
        stamp=b.new("builtin_interfaces/msg/Time", sec=3, nanosec=5),
        frame_id="base_link",
    )
    arr_t = "TrackedObjects" if tracked else "DetectedObjects"
    return b.new(f"autoware_perception_msgs/msg/{arr_t}", header=hdr, objects=[obj])


def test_autoware_objects_class_yaw_and_twist_into_message_frame() -> None:
    b = Builder(ros2_typestore())
    frame = detected_objects(_autoware(b), DecodeContext("/det"))
    d = frame.detections[0]
    assert frame.t_ns == 3_000_000_005 and frame.frame_id == "base_link"
    assert d.agent_class is AgentClass.CYCLIST and d.score == pytest.approx(0.7)
    assert d.yaw_rad == pytest.approx(math.pi / 2)
    assert (d.vx_mps, d.vy_mps) == pytest.approx((0.0, 3.0))  # object x forward -> frame y
    assert (d.length_m, d.width_m) == pytest.approx((1.8, 0.6))
    assert d.track_id is None
    ctx = DecodeContext("/trk")
    t1 = tracked_objects(_autoware(b, tracked=True), ctx).detections[0]
    t2 = tracked_objects(_autoware(b, tracked=True), ctx).detections[0]
    assert t1.track_id == t2.track_id == 1


def _vision(b: Builder, cls_id: object, ros1: bool) -> object:
    hyp = (
        b.new("vision_msgs/msg/ObjectHypothesisWithPose", id=cls_id, score=0.5)
        if ros1
        else b.new(
            "vision_msgs/msg/ObjectHypothesisWithPose",
            hypothesis=b.new("vision_msgs/msg/ObjectHypothesis", class_id=cls_id, score=0.5),
        )
    )
    det = b.new("vision_msgs/msg/Detection3D", results=[hyp])
    return b.new("vision_msgs/msg/Detection3DArray", detections=[det])


def test_vision_msgs_ros2_strings_and_ros1_integer_ids() -> None:
    b2, b1 = Builder(ros2_typestore()), Builder(ros1_typestore())
    assert (
        detection3d_array(_vision(b2, "Pedestrian", False), DecodeContext("/d"))
        .detections[0]
        .agent_class
        is AgentClass.PEDESTRIAN
    )
    ctx = DecodeContext("/d", class_map={3: AgentClass.CYCLIST})
    assert (
        detection3d_array(_vision(b1, 3, True), ctx).detections[0].agent_class is AgentClass.CYCLIST
    )
    with pytest.raises(UnknownClassError, match="integer class id 4"):
        detection3d_array(_vision(b1, 4, True), ctx)
    with pytest.raises(UnknownClassError, match="--class-map"):
        detection3d_array(_vision(b1, 1, True), DecodeContext("/d"))
    with pytest.raises(UnknownClassError, match="'spaceship'"):
        detection3d_array(_vision(b2, "spaceship", False), DecodeContext("/d"))


def _tfmsg(b: Builder, edges: list[tuple[str, str, float, float, float]], t_ns: int = 10) -> object:
    tfs = []
    for parent, child, x, y, yaw in edges:
        tr = b.new(
            "geometry_msgs/msg/Transform",
            translation=b.new("geometry_msgs/msg/Vector3", x=x, y=y, z=0.0),
            rotation=b.new(
                "geometry_msgs/msg/Quaternion",
                x=0.0,
                y=0.0,
                z=math.sin(yaw / 2),
                w=math.cos(yaw / 2),
            ),
        )
        hdr = b.new(
            "std_msgs/msg/Header",
            stamp=b.new("builtin_interfaces/msg/Time", sec=0, nanosec=t_ns),
            frame_id=parent,
        )
        tfs.append(
            b.new(
                "geometry_msgs/msg/TransformStamped", header=hdr, child_frame_id=child, transform=tr
            )
        )
    return b.new("tf2_msgs/msg/TFMessage", transforms=tfs)


def test_odometry_twist_rotated_into_map() -> None:
    b = Builder(ros2_typestore())
    yaw = math.pi / 2
    odo = b.new(
        "nav_msgs/msg/Odometry",
        child_frame_id="base_link",
        pose=b.new(
            "geometry_msgs/msg/PoseWithCovariance",
            pose=b.new(
                "geometry_msgs/msg/Pose",
                orientation=b.new(
                    "geometry_msgs/msg/Quaternion",
                    x=0.0,
                    y=0.0,
                    z=math.sin(yaw / 2),
                    w=math.cos(yaw / 2),
                ),
            ),
        ),
        twist=b.new(
            "geometry_msgs/msg/TwistWithCovariance",
            twist=b.new(
                "geometry_msgs/msg/Twist",
                linear=b.new("geometry_msgs/msg/Vector3", x=2.0, y=0.0, z=0.0),
            ),
        ),
    )
    pose = ego_from_odometry(odo)
    assert (pose.vx_mps, pose.vy_mps) == pytest.approx((0.0, 2.0))
    assert pose.frame_id == "map"  # empty frame id defaults to map


def test_keypoints_join_by_index() -> None:
    b = Builder(ros2_typestore())
    frame = detected_objects(_autoware(b), DecodeContext("/det"))
    pts = [b.new("geometry_msgs/msg/Point", x=float(i), y=0.0, z=0.0) for i in range(9)]
    agents = [
        b.new(
            "silm_msgs/msg/AgentKeypoints",
            detection_index=i,
            category=3,
            points=pts,
            confidence=np.full(9, 0.5, np.float32),
        )
        for i in (0, 5)
    ]
    msg = b.new("silm_msgs/msg/KeypointsArray", agents=agents)
    joined, orphans = attach_keypoints(frame, keypoints_array(msg))
    assert orphans == 1
    kp = joined.detections[0].keypoints
    assert kp is not None and kp.xyz_m[8, 0] == 8.0 and kp.confidence[0] == pytest.approx(0.5)


def test_roles_by_type_with_reasons_and_overrides() -> None:
    chans = [
        _ch("/perception/detection/objects", "autoware_perception_msgs/msg/DetectedObjects", cid=1),
        _ch("/perception/tracking/objects", "autoware_perception_msgs/msg/TrackedObjects", cid=2),
        _ch("/ground_truth/objects", "autoware_perception_msgs/msg/TrackedObjects", cid=3),
        _ch("/tf", "tf2_msgs/msg/TFMessage", cid=4),
        _ch("/tf_static", "tf2_msgs/msg/TFMessage", cid=5),
    ]
    roles = find_roles(chans)
    assert roles.detections is chans[0] and roles.ground_truth is chans[2]
    assert roles.ego is chans[3] and roles.tf_static == [chans[4]] and roles.tf == [chans[3]]
    assert any("chose /perception/detection/objects" in n for n in roles.notes)
    forced = find_roles(chans, RoleOverrides(detections="/perception/tracking/objects"))
    assert forced.detections is chans[1]
    with pytest.raises(TopicNotFoundError, match=r"(?s)/nope.*\n  /tf \(tf2"):
        find_roles(chans, RoleOverrides(ego="/nope"), "x.mcap")
    require_roles(roles, chans, "x.mcap")


def test_missing_roles_name_the_file_and_list_topics() -> None:
    only_chatter = [_ch("/chatter", "std_msgs/msg/String")]
    with pytest.raises(MissingRoleError, match=r"x\.mcap: no detections.*\n.*/chatter"):
        require_roles(find_roles(only_chatter), only_chatter, "x.mcap")
    no_ego = [_ch("/det", "autoware_perception_msgs/msg/DetectedObjects")]
    with pytest.raises(MissingRoleError, match="no ego pose"):
        require_roles(find_roles(no_ego), no_ego, "x.mcap")
    empty_det = [
        _ch("/det", "autoware_perception_msgs/msg/DetectedObjects", count=0),
        _ch("/odom", "nav_msgs/msg/Odometry", cid=2),
    ]
    with pytest.raises(MissingRoleError, match="has no messages"):
        require_roles(find_roles(empty_det), empty_det, "x.mcap")


def test_fast_readers_equal_generic_decoding(tmp_path: Path) -> None:
    from replay.decode import cdr_readers
    from replay.decode.ground_truth import gt_tracked_objects
    from replay.decode.keypoints import keypoints_array as slow_keypoints
    from replay.sources import open_log

    log = rl.write_mcap(tmp_path / "log.mcap", rl.LogSpec(duration_s=1.0, agents=5))
    src = open_log(log)
    dec = MessageDecoder.for_channels(src.channels())
    checked = 0
    for raw in src.raw_messages():
        ctx_a, ctx_b = DecodeContext(raw.channel.topic), DecodeContext(raw.channel.topic)
        t = raw.channel.msgtype
        if raw.channel.topic == rl.DET:
            assert cdr_readers.detected_objects(raw.data, ctx_a) == detected_objects(
                dec.decode(raw), ctx_b
            )
        elif raw.channel.topic == rl.GT:
            _same_gt(
                cdr_readers.gt_tracked_objects(raw.data, ctx_a),
                gt_tracked_objects(dec.decode(raw), ctx_b),
            )
            assert cdr_readers.tracked_objects(raw.data, ctx_a) == tracked_objects(
                dec.decode(raw), ctx_b
            )
        elif t == "silm_msgs/msg/KeypointsArray":
            ka, kb = cdr_readers.keypoints_array(raw.data, ctx_a), slow_keypoints(dec.decode(raw))
            assert (ka.t_ns, ka.frame_id, ka.detections_topic) == (
                kb.t_ns,
                kb.frame_id,
                kb.detections_topic,
            )
            assert ka.by_index.keys() == kb.by_index.keys()
            for k in ka.by_index:
                assert np.array_equal(ka.by_index[k].xyz_m, kb.by_index[k].xyz_m)
                assert np.array_equal(ka.by_index[k].confidence, kb.by_index[k].confidence)
        else:
            continue
        checked += 1
    assert checked == 30
    assert cdr_readers.same_layout(
        dec.store(2), ros2_typestore(), "autoware_perception_msgs/msg/DetectedObjects"
    )
    text = "std_msgs/Header header\nstring note\n" + SEP + "MSG: std_msgs/Header\n"
    text += "builtin_interfaces/Time stamp\nstring frame_id\n"
    kp = _ch("/kp", "silm_msgs/msg/KeypointsArray", schema_enc="ros2msg", text=text)
    other = MessageDecoder.for_channels([kp])
    assert not cdr_readers.same_layout(
        other.store(2), ros2_typestore(), "silm_msgs/msg/KeypointsArray"
    )


def _same_gt(cols: Any, frame: Any) -> None:
    """The fast reader's ground-truth columns equal the generic frame's, to the bit."""
    from replay.decode.ground_truth import GtColumns

    ref = GtColumns.of(frame)
    assert (cols.t_ns, cols.frame_id, cols.keys, cols.classes) == ref[:4]
    assert (cols.xy.dtype, cols.xy.shape) == (ref.xy.dtype, (len(frame.objects), 2))
    assert cols.xy.tobytes() == ref.xy.tobytes()


def _footprint_shape(b: Any) -> Any:
    """A polygon Shape (three footprint points, a 4 x 2 x 1.5 m box)."""
    pts = [b.new("geometry_msgs/msg/Point32", x=float(i), y=1.0, z=0.0) for i in range(3)]
    poly = b.new("geometry_msgs/msg/Polygon", points=pts)
    dims = b.new("geometry_msgs/msg/Vector3", x=4.0, y=2.0, z=1.5)
    return b.new("autoware_perception_msgs/msg/Shape", type=2, footprint=poly, dimensions=dims)


def test_fast_readers_equal_generic_on_multi_class_and_footprint_objects() -> None:
    """The direct readers' rarer paths: several classifications, a footprint polygon."""
    from replay.decode import cdr_readers
    from replay.decode.ground_truth import gt_tracked_objects

    b, store = Builder(ros2_typestore()), ros2_typestore()
    for tracked in (False, True):
        msg: Any = _autoware(b, tracked=tracked)
        obj = msg.objects[0]
        shape = _footprint_shape(b)
        one = obj.classification[1:]  # one entry: (6, 0.8)
        other = type(obj)(**{**obj.__dict__, "shape": shape, "classification": one})
        msg = type(msg)(header=msg.header, objects=[obj, other, obj])
        typename = f"autoware_perception_msgs/msg/{'Tracked' if tracked else 'Detected'}Objects"
        data = bytes(store.serialize_cdr(msg, typename))
        reader = cdr_readers.tracked_objects if tracked else cdr_readers.detected_objects
        generic = tracked_objects if tracked else detected_objects
        got = reader(data, DecodeContext("/x"))
        msg = store.deserialize_cdr(data, typename)  # float32 fields as the reader sees them
        assert got == generic(msg, DecodeContext("/x"))
        assert [d.agent_class for d in got.detections] == [AgentClass.CYCLIST] * 3  # 6 (0.8) wins
        assert got.detections[1].length_m == 4.0
        if tracked:
            ctx_a, ctx_b = DecodeContext("/gt"), DecodeContext("/gt")
            _same_gt(cdr_readers.gt_tracked_objects(data, ctx_a), gt_tracked_objects(msg, ctx_b))


def _same_columns(a: Any, b: Any) -> None:
    assert (a.t_ns, a.frame_ids, a.classes, a.track_ids) == (
        b.t_ns,
        b.frame_ids,
        b.classes,
        b.track_ids,
    )
    assert a.vals.shape == b.vals.shape and np.array_equal(a.vals, b.vals)
    # the tracker's keypoint block of each (a list of Keypoints or a KeypointBlock), to the bit
    ra, rb = _keypoint_rows(a.keypoints, len(a)), _keypoint_rows(b.keypoints, len(b))
    assert (ra.dtype, ra.shape) == (rb.dtype, rb.shape) and ra.tobytes() == rb.tobytes()


def test_column_readers_equal_the_columns_of_the_frames(tmp_path: Path) -> None:
    """The pipeline's readers go straight to the tracker's columns: the same values as the
    columns of the ``DetectionFrame`` readers, keypoints attached the same way too."""
    from replay.decode import cdr_readers
    from replay.sources import open_log
    from tracking.ingest import DetectionColumns

    log = rl.write_mcap(tmp_path / "log.mcap", rl.LogSpec(duration_s=1.0, agents=6))
    src = open_log(log)
    raws = list(src.raw_messages())
    src.close()
    kps = [
        cdr_readers.keypoints_array(r.data, DecodeContext("/k"))
        for r in raws
        if r.channel.topic == rl.KPS
    ]
    dets = [r for r in raws if r.channel.topic in (rl.DET, rl.GT)]
    assert len(dets) == 20 and len(kps) == 10
    for raw in dets:
        tracked = raw.channel.topic == rl.GT
        ctx_a, ctx_b = DecodeContext("/x"), DecodeContext("/x")
        cols = (
            cdr_readers.tracked_objects_columns if tracked else cdr_readers.detected_objects_columns
        )(raw.data, ctx_a)
        frame = (cdr_readers.tracked_objects if tracked else cdr_readers.detected_objects)(
            raw.data, ctx_b
        )
        _same_columns(cols, DetectionColumns.of(frame))
        kp = next(k for k in kps if k.t_ns == frame.t_ns)
        joined_c, orphans_c = attach_keypoints(cols, kp)
        joined_f, orphans_f = attach_keypoints(frame, kp)
        assert orphans_c == orphans_f
        assert isinstance(joined_f, DetectionFrame)
        _same_columns(joined_c, DetectionColumns.of(joined_f))
    b, store = Builder(ros2_typestore()), ros2_typestore()
    for tracked in (False, True):  # several classifications, a footprint polygon
        msg: Any = _autoware(b, tracked=tracked)
        obj = msg.objects[0]
        shape = _footprint_shape(b)
        other = type(obj)(**{**obj.__dict__, "shape": shape})
        msg = type(msg)(header=msg.header, objects=[obj, other, obj])
        typename = f"autoware_perception_msgs/msg/{'Tracked' if tracked else 'Detected'}Objects"
        data = bytes(store.serialize_cdr(msg, typename))
        cols = (
            cdr_readers.tracked_objects_columns if tracked else cdr_readers.detected_objects_columns
        )(data, DecodeContext("/x"))
        frame = (cdr_readers.tracked_objects if tracked else cdr_readers.detected_objects)(
            data, DecodeContext("/x")
        )
        _same_columns(cols, DetectionColumns.of(frame))
