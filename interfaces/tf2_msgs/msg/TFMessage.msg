# A batch of transforms, as tf2 broadcasts them on /tf and /tf_static: each one is the pose of
# child_frame_id in header.frame_id at header.stamp.
geometry_msgs/TransformStamped[] transforms
