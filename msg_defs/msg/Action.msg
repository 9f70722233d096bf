# One executed action a_t: the answer to the Observation of the same episode and step.
std_msgs/Header header          # stamp: copied from the observation it answers
uint64 episode                  # episode of that observation
uint64 step                     # step of that observation
float64[] data                  # a_t
