"""The scenario generator: seeded synthetic intersection traffic and its log writers.

``replay.generate.scenario`` simulates ground truth and perception;
``replay.generate.writers`` writes MCAP, rosbag2 and ROS 1 logs and an npz export.
"""
