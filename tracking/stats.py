"""Counts of everything the tracker skipped, repaired or found odd in its input."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(slots=True)
class TrackerStats:
    """Counters of a :class:`tracking.tracker.MultiObjectTracker` run.

    Nothing the tracker skips goes uncounted; a caller reports ``as_dict()``.
    """

    frames: int = 0  # frames processed
    detections: int = 0  # detections used
    empty_frames: int = 0  # processed frames with no detection
    duplicate_frames: int = 0  # same stamp as the previous frame: skipped
    out_of_order_frames: int = 0  # older than the previous frame: skipped
    unknown_frame_detections: int = 0  # frame id neither map nor a body frame: skipped
    no_pose_frames: int = 0  # body-frame frames without an ego pose within tolerance
    no_pose_detections: int = 0  # their detections: skipped
    nearest_pose_frames: int = 0  # only poses on one side: the nearest one was used
    nonfinite_detections: int = 0  # NaN/inf in a field: skipped
    bad_size_detections: int = 0  # a box side <= 0 or above the bound: skipped
    out_of_bounds_detections: int = 0  # position beyond the bound: skipped
    unknown_class_detections: int = 0  # class not configured: skipped
    below_score_detections: int = 0  # score below TrackerConfig.min_score: skipped
    capped_frames: int = 0  # frames over TrackerConfig.max_detections_per_frame
    capped_detections: int = 0  # their lowest-scored detections beyond it: skipped
    duplicate_detections: int = 0  # a lower-scored duplicate box (TrackerConfig.nms_radius_m)
    unborn_detections: int = 0  # left over but below TrackerConfig.birth_min_score: no track
    duplicate_id_detections: int = 0  # follow_ids: a source id twice in a frame (2nd associated)
    class_mismatch_detections: int = 0  # follow_ids: id followed although the class changed
    bad_keypoint_detections: int = 0  # keypoints NaN or far off their box: used without them
    heading_flips: int = 0  # box headings turned by pi to match the track
    nonfinite_poses: int = 0  # skipped
    duplicate_poses: int = 0  # skipped
    late_poses: int = 0  # older than the newest pose: put in time order and used
    wrong_frame_poses: int = 0  # not body frame in map: skipped
    log_gaps: int = 0  # gaps longer than max_gap_s: every track ended
    tracks_created: int = 0
    tracks_confirmed: int = 0
    tracks_deleted: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters by name."""
        return asdict(self)

    def skipped_detections(self) -> int:
        """Detections not used, whatever the reason."""
        return (
            self.unknown_frame_detections
            + self.no_pose_detections
            + self.nonfinite_detections
            + self.bad_size_detections
            + self.out_of_bounds_detections
            + self.unknown_class_detections
            + self.below_score_detections
            + self.capped_detections
            + self.duplicate_detections
        )
