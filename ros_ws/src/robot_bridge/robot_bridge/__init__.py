"""robot_bridge: the project's robot contract over any FollowJointTrajectory arm."""
