# sensor_msgs/msg/PointCloud2: ROS 2 Humble, the fields and constants of rosbags' Stores.ROS2_HUMBLE.
std_msgs/Header header
uint32 height
uint32 width
sensor_msgs/PointField[] fields
bool is_bigendian
uint32 point_step
uint32 row_step
uint8[] data
bool is_dense
