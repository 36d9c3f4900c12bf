"""ROS 2 adapters: everything that imports rclpy or message types."""
