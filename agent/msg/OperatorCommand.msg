# An operator's command to every bridge of a fleet (FLEET/_ops/estop): stop (latched) or resume.
uint8 ACTION_STOP=0
uint8 ACTION_RESUME=1
std_msgs/Header header
uint8 action
uint32 seq              # chosen by the operator's command; bridges echo it in their status
