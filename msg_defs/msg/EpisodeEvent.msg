# Published by the sim node on episode boundaries.
std_msgs/Header header
uint8 RESET=0
uint8 TERMINATED=1
uint8 TRUNCATED=2
uint8 event
uint64 episode                  # episode index since the sim started
uint64 step                     # steps taken in this episode when the event happened
float64 episode_return          # sum of rewards so far in this episode
int64 seed                      # reset seed of this episode (-1 if none)
