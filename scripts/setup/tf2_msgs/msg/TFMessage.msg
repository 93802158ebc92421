# The transforms of one /tf or /tf_static message (the interface of tf2_msgs/msg/TFMessage).
geometry_msgs/TransformStamped[] transforms
