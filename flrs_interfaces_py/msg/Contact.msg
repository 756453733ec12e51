# One frictional contact on a rigid object: a point contact, or a soft finger
# (torsional_friction > 0), with optional bounds on its normal force.
# All vectors are expressed in the object frame, i.e. the frame_id of the
# ContactGeometry header that carries this contact.
# Every field added after the first release has a default that means the model of
# that release (an unnamed point contact without force bounds), so a sender that
# does not know the new fields gets what it got before.

# Name of the contact (e.g. the finger "index_tip"); ContactForces.names repeats it
# and error messages quote it.  Optional: empty = unnamed.  Non-empty names must be
# unique within a geometry.
string name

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

# Normal force bounds [N] on f_n = n . f (n the unit normal), for an engaged contact
# with a friction cone: min_normal_force <= f_n <= max_normal_force.
# min_normal_force: >= 0 and finite; default 0 (no minimum).  A positive minimum is
# the grip that holds the object at zero wrench.  Must be 0 on a bidirectional
# contact (it has no normal force to bound from below).
float64 min_normal_force 0.0

# max_normal_force: the ceiling.  NO CEILING IS WRITTEN 0 (the default), and +inf is
# accepted with the same meaning; any other value must be > 0, finite and
# >= min_normal_force.  (0 and not inf, because YAML files, ROS parameters and many
# users' tools cannot write an infinity; a ceiling of 0 would be a contact that
# cannot push at all: set engagement 0 for that.)  On a bidirectional contact it
# bounds the force magnitude |f|.  Negative or NaN values are rejected.
float64 max_normal_force 0.0

# Soft-finger coefficient gamma [m] (Murray, Li and Sastry 1994): the contact may
# also apply a moment tau [N m] about its normal with |tau| <= gamma * f_n
# (ContactForces.torques reports it).  >= 0 and finite; default 0 = a point contact
# (no torsion).  Must be 0 on a bidirectional contact.
float64 torsional_friction 0.0
