# An agent's health, a few times a second: its state, which neighbours are stale, and its counters.
# state uses the ControlVelocity.STATE_* values.
std_msgs/Header header
string robot
uint8 state
string[] stale_neighbours  # neighbours, and robots last seen within sensing range, whose data is stale
uint64 cycles           # commands computed (one per control point, or per period in timer mode)
uint64 zero_cycles      # of which zero (starting, stale, no pose, invalid)
uint64 received         # messages taken in (own pose and neighbours)
uint64 malformed        # messages dropped: undecodable, non-finite, wrong sender or frame
uint64 out_of_order     # messages dropped: a duplicate or straggler by the sender's sequence number
uint64 published        # messages this agent published (every key)
uint64 stamp_refused    # messages dropped: stamped ahead of the window around the sender's measured clock offset
uint64 late             # messages dropped: stamped behind that window (delayed on the way, or a stamp in the past)
uint64 out_of_bounds    # messages dropped: a position beyond the fleet's arena or a field out of range
uint64 implausible_motion  # messages dropped: the point moved faster than its robot can
uint64 rate_limited     # messages dropped: the sender exceeded its rate
uint64 restarts         # senders seen restarting (their sequence number started again)
uint64 clock_jumps      # senders whose clock stepped (the offset measured again)
string[] offset_peers   # senders whose clock offset is measured: this robot (its bridge) and neighbours
float64[] offset_s      # s, each one's offset: this agent's clock minus its stamps, fastest delivery included
uint64 filter_active    # cycles in which the safety filter changed the law's velocity
uint64 filter_infeasible  # cycles in which its constraints could not all be met (u is zero)
uint64 escapes          # deadlock escapes started
uint64 unknown_senders  # relative positions dropped: the sender is no robot of the fleet
string[] near           # robots within sensing range at the last cycle (neighbours included)
uint32 version          # the formation version this agent computes in (0: the fleet file's formation)
uint64 version_mismatch  # cycles without a law evaluation: a neighbour's data was of another version
uint64 shape_refused    # operator shapes refused (invalid for this fleet, or not one of its shapes)
