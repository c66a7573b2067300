"""What a robot is: TurtleBot3 odometry in, velocity commands out, over every path a TurtleBot3 can be reached."""
