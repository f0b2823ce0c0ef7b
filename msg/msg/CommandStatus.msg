# Result of validating a TendonCommand.

std_msgs/Header header

# True if the command was accepted (possibly clamped), false if it was rejected.
bool accepted

# Human-readable reason for a rejection or clamp; empty when accepted unchanged.
string reason

# Names of the tendons the command referred to.
string[] names
