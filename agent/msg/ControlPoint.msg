# A robot's own control point and heading in the fleet frame, from its bridge to its agent (a local key).
# header.stamp: when the odometry it comes from was received; header.frame_id: the fleet frame.
std_msgs/Header header
string robot
uint32 seq              # the bridge's counter; echoed back in ControlVelocity.pose_seq
float64 x               # m
float64 y               # m
float64 heading         # rad
