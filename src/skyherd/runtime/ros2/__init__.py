"""The three roles as ROS 2 nodes (rclpy, stock messages; ``skyherd.transport.ros2_topics`` has the topics).

Each node is a thin adapter: the robot node runs ``ground.law.robot_step`` (through ``GroundRobot``), the
aerial node ``aerial.agent.AerialAgent``, the world node the world of ``sim.compose.build_world`` and the
``sim.record.Recorder`` of every run. Needs ``skyherd[ros2]``.
"""
