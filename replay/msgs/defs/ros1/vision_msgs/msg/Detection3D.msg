Header header
ObjectHypothesisWithPose[] results
BoundingBox3D bbox
# The points that generated the detection; may be empty.
sensor_msgs/PointCloud2 source_cloud
