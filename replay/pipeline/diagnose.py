"""Why a run predicted nothing, or could not use much of its input, in the user's words.

The run's counters (tracker statistics, the placement of frames, decode
failures) say what happened to every input message; these functions turn
the largest losses into one sentence with the counts, for the error of a run
that predicted no agent and for the warning of one that lost most of its
detections.
"""

from __future__ import annotations

from typing import Any

from replay.decode.placement import Placement

# tracker stats key -> what it means, for the detections it counts
_DROPS = {
    "unknown_frame_detections": "were in a frame that could not be placed",
    "no_pose_detections": "had no ego pose within 0.2 s of their stamp",
    "unknown_class_detections": "had a class the tracker does not track",
    "nonfinite_detections": "had NaN or infinite values (or a quaternion that is no rotation)",
    "bad_size_detections": "had a zero, negative or absurd box size",
    "out_of_bounds_detections": "lay absurdly far away",
    "below_score_detections": "scored below --min-score",
    "capped_detections": "were beyond the most a frame keeps (the lowest-scored)",
}


def lost_detections(tracker: dict[str, Any]) -> list[tuple[int, str]]:
    """(count, why) of every kind of detection the tracker left out, largest first."""
    out = [(int(tracker.get(k, 0)), why) for k, why in _DROPS.items() if tracker.get(k, 0)]
    return sorted(out, reverse=True)


def nothing_predicted(
    tracker: dict[str, Any],
    place: Placement,
    decode_failures: dict[str, int],
    detections_topic: str,
) -> str:
    """The reason a run predicted no agent, with the counts."""
    frames = int(tracker.get("frames", 0))
    used = int(tracker.get("detections", 0))
    lost = lost_detections(tracker)
    total = used + sum(n for n, _ in lost)
    failed = decode_failures.get(detections_topic, 0)
    if frames == 0 and failed:
        return f"all {failed} messages of {detections_topic} failed to decode"
    if frames == 0:
        return f"no message of {detections_topic} was read in the time window"
    if total == 0:
        return f"the {frames} messages of {detections_topic} hold no detection"
    parts = [f"{n} of {total} detections {why}" for n, why in lost]
    problem = place.problem()
    if problem is not None:
        parts.insert(0, problem)
    if int(tracker.get("wrong_frame_poses", 0)) or place.wrong_frame_poses:
        n = max(int(tracker.get("wrong_frame_poses", 0)), place.wrong_frame_poses)
        parts.append(f"{n} ego poses were in a frame that could not be related to {place.world!r}")
    if used:
        confirmed = int(tracker.get("tracks_confirmed", 0))
        parts.append(
            f"{used} detections were tracked into {confirmed} confirmed tracks, "
            "none with enough history at a prediction time"
        )
    return "; ".join(parts)


# tracker stats key -> what happened to the frames or poses it counts
_OTHER_DROPS = {
    "duplicate_frames": "detection messages repeated the previous stamp: skipped",
    "out_of_order_frames": "detection messages were older than the one before: skipped",
    "nonfinite_poses": "ego poses had NaN or infinite values (or a quaternion that is no "
    "rotation): skipped",
    "duplicate_poses": "ego poses repeated the previous stamp: skipped",
    "bad_keypoint_detections": "detections had keypoints that were NaN or far outside their "
    "box: tracked without keypoints",
}


def unused_input(
    tracker: dict[str, Any],
    decode_failures: dict[str, int],
    first_failure: dict[str, str],
    detections_topic: str = "detections",
    cap: int = 0,
) -> list[str]:
    """One warning for each kind of input a run that predicted something could not use.

    Detections left out on purpose (``--min-score``) are not warned about; those in a
    frame that could not be placed are the placement's own warning.
    """
    out = [
        f"{topic}: {n} messages could not be decoded (first: {first_failure.get(topic, '?')})"
        for topic, n in sorted(decode_failures.items())
        if n
    ]
    used = int(tracker.get("detections", 0))
    lost = lost_detections(tracker)
    total = used + sum(n for n, _ in lost)
    out += [
        f"{n} of {total} detections {why}: skipped"
        for n, why in lost
        if why
        not in (
            _DROPS["below_score_detections"],
            _DROPS["unknown_frame_detections"],
            _DROPS["capped_detections"],
        )
    ]
    if tracker.get("capped_frames", 0):
        out.append(
            f"{detections_topic}: {int(tracker['capped_frames'])} messages held more "
            f"than {cap} usable detections; the highest-scored {cap} of each were "
            f"tracked, {int(tracker['capped_detections'])} others left out"
        )
    out += [f"{int(tracker[k])} {why}" for k, why in _OTHER_DROPS.items() if tracker.get(k, 0)]
    return out


def keypoint_losses(topic: str, frames_without: int, unmatched: int, orphans: int) -> list[str]:
    """One warning for each kind of keypoints the run could not attach to detections."""
    out = []
    if frames_without:
        out.append(
            f"{topic}: {frames_without} detection messages had no keypoints message of "
            "their stamp: tracked without keypoints"
        )
    if unmatched:
        out.append(
            f"{topic}: {unmatched} keypoints messages matched no detections message "
            "(by stamp): left out"
        )
    if orphans:
        out.append(f"{topic}: {orphans} keypoint entries named no detection: left out")
    return out
