"""Tracking room: agent/detection/ego types, Kalman tracking, fixed-rate histories.

Imports only numpy, scipy and filterpy (no other project code).
"""

from tracking.types import (
    NUM_KEYPOINTS,
    AgentClass,
    AgentHistory,
    Detection,
    DetectionFrame,
    EgoPose,
    Keypoints,
    Track,
    TrackState,
    TrackStatus,
)


class TrackingError(Exception):
    """Root of the errors raised by the tracking room."""


__all__ = [
    "NUM_KEYPOINTS",
    "AgentClass",
    "AgentHistory",
    "Detection",
    "DetectionFrame",
    "EgoPose",
    "Keypoints",
    "Track",
    "TrackState",
    "TrackStatus",
    "TrackingError",
]
