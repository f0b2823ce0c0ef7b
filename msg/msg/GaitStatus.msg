# Progress of the gait generator.

std_msgs/Header header

# True while the gait is being executed.
bool running

# Number of completed gait cycles since start (dimensionless count).
uint32 cycle

# Current phase within the cycle, 0 .. phases_per_cycle - 1.
uint32 phase

# Number of phases in one gait cycle.
uint32 phases_per_cycle

# Names of the tendons contracted in the current phase.
string[] contracted
