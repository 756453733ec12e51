# The set of contacts on one object.
# header.frame_id = the object frame in which all contacts are given.
# header.stamp    = when this geometry became valid.
std_msgs/Header header

# The contacts, in a fixed order; ContactForces.forces uses the same order.
Contact[] contacts
