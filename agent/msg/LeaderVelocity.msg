# The virtual leader's velocity, from the operator (triform fleet move) to every agent (FLEET/_ops/leader).
# Every agent adds it to its law's command, so the formation moves with the leader and keeps its shape.
# header.stamp: when it was sent (wall clock); header.frame_id: the fleet frame.
# The velocity holds until the next message; an agent that has heard none for its timeout adds nothing.
std_msgs/Header header
uint32 seq              # the operator's counter, one more per message
float64 vx              # m/s
float64 vy              # m/s
