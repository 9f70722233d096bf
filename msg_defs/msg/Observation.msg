# One observation s_t of a control loop, stamped and tagged: what the shipped sim publishes
# (parameter message_type: stamped). The monitor pairs it with the Action of the same episode
# and step - 1 whatever the arrival order (plain Float64MultiArray inputs pair in arrival order,
# or by the step tag in layout.dim[0].label).
std_msgs/Header header          # stamp: when s_t was measured (sim time with use_sim_time)
uint64 episode                  # episode index
uint64 step                     # step of s_t within the episode (0 after a reset)
float64[] data                  # s_t
