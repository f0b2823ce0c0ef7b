# Command new maximum tendon lengths l_k (the length a tendon may not exceed;
# shortening it contracts the tendon).
# names[i] and lengths[i] belong together; both arrays have the same size.
# Tendons not named keep their current maximum length.

std_msgs/Header header

# Tendon names as defined by the truss configuration (e.g. "t0", "t1").
string[] names

# Maximum tendon lengths, metres (m).
float64[] lengths
