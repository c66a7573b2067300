"""What a robot thinks: formations, the control law, kinematics, metrics, and the agent process."""
