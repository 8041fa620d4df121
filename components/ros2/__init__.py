"""The ROS 2 bridges: message definitions and their CDR (messages), DDS through Cyclone DDS (link), the
robots' topics and message kinds (robots). docs/ros2.md."""
