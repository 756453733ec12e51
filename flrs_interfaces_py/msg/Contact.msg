# One frictional point contact on a rigid object.
# All vectors are expressed in the object frame, i.e. the frame_id of the
# ContactGeometry header that carries this contact.

# Contact point in the object frame [m].
geometry_msgs/Point position

# Inward surface normal, pointing into the object [unitless].
# Must be nonzero; the solver normalizes it, so any length is accepted.
geometry_msgs/Vector3 normal

# Coulomb friction coefficient mu [unitless], must be > 0.
# There is no default on purpose: a friction of 0 is rejected as invalid input.
float64 friction

# Engagement of the contact in [0, 1] (dissertation appendix A.1) [unitless].
# 1 = fully engaged, 0 = not engaged.
float64 engagement 1.0

# Dissertation appendix A.3: true = the contact can push and pull (e.g. a
# bonded or suction contact); no friction cone constraint applies to it.
bool bidirectional
