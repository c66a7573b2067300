# The network emulator's counters (simulation only), summed over every link.
std_msgs/Header header
uint64 offered          # messages the agents sent, times the receivers they were meant for
uint64 passed           # delivered (duplicates included)
uint64 dropped          # lost on purpose
uint64 delayed          # delivered later than they arrived
uint64 duplicated       # delivered twice
uint64 reordered        # held back so that a later message overtakes them
