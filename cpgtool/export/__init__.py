"""Exports for a robot's controller: the CPG as standalone C, a run as ROS 2 trajectories."""
