# vision_msgs (ROS 2): a class hypothesis. class_id is a free string ("car", "pedestrian" ...).
string class_id
float64 score
