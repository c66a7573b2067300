# The one message agents exchange: the sender's control point relative to a reference frame's origin.
# A neighbour i forms l_ij = p_i - p_j from it (both points in the same reference frame).
# header.stamp: when the sender's control point was measured (wall clock).
# header.frame_id: the reference frame (the fleet frame).
std_msgs/Header header
string sender           # the robot whose control point this is, e.g. tb3_0
uint32 seq              # the sender's counter, one more per message (starts at 1)
float64 x               # m
float64 y               # m
