# A bridge's health, a few times a second: its state, counters and command latency.
uint8 STATE_STARTING=0  # no odometry yet
uint8 STATE_DRIVING=1   # commands from the agent go to the robot
uint8 STATE_AGENT_STALE=2  # the agent's command is older than the timeout: zero velocity sent
uint8 STATE_ODOM_STALE=3   # odometry is older than the timeout: zero velocity sent
std_msgs/Header header
string robot
uint8 state
uint64 odom_received
uint64 odom_malformed
uint64 commands_received   # taken in from the agent
uint64 commands_malformed
uint64 cmd_sent         # cmd_vel samples sent (zeros included)
uint64 zero_sent        # of which zero velocity from the watchdog
uint64 published        # messages this bridge published on fleet keys (pose, status)
float64 latency_p50     # s, odometry in -> cmd_vel out, over the last window
float64 latency_p99     # s
uint64 commands_out_of_order  # dropped: a duplicate or straggler by the agent's sequence number
uint64 commands_stamp_refused # dropped: stamped ahead of the window around the agent's measured clock offset
uint64 commands_implausible   # dropped: a field out of range, or over the rate limit
uint64 odom_stamp_refused     # odometry dropped: stamped ahead of the window around the robot's measured offset
uint64 late                   # commands and odometry dropped: stamped behind their window (delayed on the way)
uint64 odom_implausible       # odometry dropped: beyond the arena, jumping faster than the robot can, or too fast
float64 agent_offset_s  # s, this bridge's clock minus the agent's stamps, fastest delivery included (0: none yet)
float64 robot_offset_s  # s, likewise for the robot's odometry stamps
uint8 STATE_STOPPED=4          # latched by the operator (triform fleet stop): zero velocity until a resume
uint8 STATE_NO_STOP_CHANNEL=5  # the operator's stop channel is not heard: zero velocity until it is
uint8 STATE_CMD_VEL_REFUSED=6  # the robot's cmd_vel reader has another type than configured: nothing sent
bool latched            # the operator's stop holds (also while the state says why else it is stopped)
uint32 operator_seq     # the last operator command this bridge took (0: none), its acknowledgement
uint64 pose_received    # map-frame poses of the robot's pose source taken (0: odometry is the source)
uint64 frames_refused   # odometry and poses dropped: a frame id other than the robot's (odom, map, mocap frame)
