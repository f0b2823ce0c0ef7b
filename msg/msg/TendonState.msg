# State of all tendons of the truss. All arrays have the same size and are
# indexed like names.

std_msgs/Header header

# Tendon names as defined by the truss configuration.
string[] names

# Current commanded maximum lengths l_k, metres (m).
float64[] max_lengths

# Actual vertex-to-vertex lengths, metres (m).
float64[] lengths

# Tendon tensions, newtons (N); 0 for a slack tendon.
float64[] tensions
