"""ROS messages → project types: detections, ego poses, keypoints, ground truth; input roles.

Reading bytes is :mod:`replay.sources`; this package turns one message of one
ROS type into tracking types, one small function a type.
"""
