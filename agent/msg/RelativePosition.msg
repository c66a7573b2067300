# The one message agents exchange: the sender's control point relative to a reference frame's origin.
# A neighbour i forms l_ij = p_i - p_j from it (both points in the same reference frame).
# header.stamp: when the sender's control point was measured (wall clock).
# header.frame_id: the reference frame (the fleet frame).
# vx, vy: the control point's velocity the sender applies from then on, so a receiver can predict it to the
# present; a message without them (the earlier format) decodes with zero velocity.
# version: the formation version the sender computes in (FormationShape.version; 0: the fleet file's
# formation); a message without it (the earlier format) decodes as version 0.
std_msgs/Header header
string sender           # the robot whose control point this is, e.g. tb3_0
uint32 seq              # the sender's counter, one more per message (starts at 1)
float64 x               # m
float64 y               # m
float64 vx              # m/s
float64 vy              # m/s
uint32 version          # the sender's formation version
