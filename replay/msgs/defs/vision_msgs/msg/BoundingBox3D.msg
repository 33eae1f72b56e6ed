# Box centre pose and size (x, y, z extents in metres).
geometry_msgs/Pose center
geometry_msgs/Vector3 size
