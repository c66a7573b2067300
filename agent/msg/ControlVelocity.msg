# The control point's desired velocity u_i, from an agent to its bridge (a local key).
# header.stamp: when it was computed; header.frame_id: the fleet frame.
uint8 STATE_STARTING=0  # no input yet: u is zero
uint8 STATE_RUNNING=1   # u comes from the law
uint8 STATE_STALE=2     # a neighbour's data is older than the timeout: u is zero
uint8 STATE_NO_POSE=3   # the own control point is missing or stale: u is zero
uint8 STATE_INVALID=4   # the law gave a non-finite value: u is zero
uint8 STATE_STOPPED=5   # the agent is shutting down: u is zero
uint8 STATE_NEAR_STALE=6  # a robot last seen within sensing range has gone silent: u is zero
uint8 STATE_INFEASIBLE=7  # the safety filter's constraints cannot all be met (a pair inside its clearance): u is zero
std_msgs/Header header
string robot
uint32 seq              # the agent's counter
uint32 pose_seq         # ControlPoint.seq the command was computed from (0 when none)
uint8 state
float64 ux              # m/s
float64 uy              # m/s
