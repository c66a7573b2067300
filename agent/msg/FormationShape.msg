# The operator's formation for a whole fleet (FLEET/_ops/shape, `triform fleet shape`): the same robots in
# another formation. Every agent validates it as a fleet file's formation is and, if valid, computes in it from
# then on; `triform router --fleet` keeps the last one for agents that start later.
std_msgs/Header header
uint32 version          # chosen by the operator, above the fleet's current (the fleet file's formation is 0)
string formation        # the formation, JSON of its resolved spec (agent.formation.Formation.to_spec())
