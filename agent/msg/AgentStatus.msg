# An agent's health, a few times a second: its state, which neighbours are stale, and its counters.
# state uses the ControlVelocity.STATE_* values.
std_msgs/Header header
string robot
uint8 state
string[] stale_neighbours
uint64 cycles           # law evaluations (one per control period)
uint64 zero_cycles      # periods that output zero (starting, stale, no pose, invalid)
uint64 received         # valid messages taken in (own pose and neighbours)
uint64 malformed        # messages dropped: undecodable, non-finite, wrong sender or frame
uint64 out_of_order     # messages dropped: not newer than the last one from the same sender
uint64 published        # messages this agent published (every key)
