"""ROS 2 plumbing shared by every pneutdc node (rclpy; the ROS-free cores never import it)."""
