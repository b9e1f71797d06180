# CRTK operating state (collaborative-robotics crtk_msgs/operating_state), as the dVRK publishes
# it on <arm>/operating_state. Standard states: DISABLED, ENABLED, PAUSED, FAULT.
std_msgs/Header header
string state
bool is_homed
bool is_busy
