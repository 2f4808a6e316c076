"""The CPG live on a ROS 2 graph: ROS 2's message types on DDS (Cyclone DDS's Python
binding, no ROS 2 install), the streaming loop that publishes ``OnlineCPG``'s references to a
ros2_control controller and hears the robot's ``/joint_states``, and a MuJoCo robot that
stands in for a real one on the same topics (docs/ros2_live.md)."""
