# Contact forces that balance a commanded object wrench, with the solver's status.
# Only STATUS_CONVERGED means the forces are valid: W F = Q holds and every
# contact force lies in its friction cone, within its normal force bounds and (soft
# fingers) with its torsional moment within |tau| <= gamma f_n.  Any other status:
# do not apply them.

# No status has been set (message default); the forces are not valid.
uint8 STATUS_UNSET=0
# Solved: W F = Q and every contact in its friction cone; the forces are valid.
uint8 STATUS_CONVERGED=1
# Iteration limit reached before all contacts were in their cones; forces not valid.
uint8 STATUS_NOT_CONVERGED=2
# No contact forces exist that balance the wrench inside the cones (and the normal
# force bounds: a wrench too large for the ceilings, a minimum grip that cannot be
# balanced); forces not valid.
uint8 STATUS_INFEASIBLE=3
# The geometry or wrench was malformed (NaN, zero normal, friction <= 0, ...), or the
# request was refused (the solve service of a node that is not active); message says
# which; forces not valid.
uint8 STATUS_INVALID_INPUT=4
# No contact geometry has been received yet; forces not valid.
uint8 STATUS_NO_GEOMETRY=5
# No wrench command has been received yet; forces not valid.
uint8 STATUS_NO_COMMAND=6
# The latest wrench command is older than allowed; forces not valid.
uint8 STATUS_STALE_COMMAND=7
# The solver raised an internal error; forces not valid.
uint8 STATUS_SOLVER_ERROR=8

# stamp = when solved; frame_id = object frame of the geometry.
std_msgs/Header header

# header.stamp of the WrenchStamped command this answers.
builtin_interfaces/Time command_stamp

# The geometry the forces were solved with: the header.stamp of its ContactGeometry
# (the contact_geometry topic, or the geometry of a SolveGrasp request), or, when that
# stamp is zero, and for the default geometry of the node's parameters, the node's
# clock when the geometry was taken into use.  Zero when nothing was solved for a
# geometry (STATUS_NO_GEOMETRY, a rejected geometry, a refused request).
builtin_interfaces/Time geometry_stamp

# The contacts' names (Contact.name; empty for an unnamed contact), same order as
# forces; empty when forces is.
string[] names

# Contact forces in the object frame [N], one per contact, in the same order
# as the contacts of the geometry.
geometry_msgs/Vector3[] forces

# Per contact mu * f_n - |f_t| [N]; >= 0 inside the friction cone;
# 1.7976931348623157e308 (the largest float64) for bidirectional contacts, which
# have no cone. Same order as forces. No field of this message is ever NaN or inf.
# For soft fingers it covers the torsional limit as well, as flrs_core's
# SolveResult.friction_margin defines it (README, "The library").
float64[] friction_margin

# Moment of each contact about its unit normal n [N m] (soft fingers: the object
# feels tau n at the contact besides the force), same order as forces; 0 for point
# contacts (torsional_friction 0).
float64[] torques

# Capacity of the grasp along the commanded wrench Q: the largest t >= 0 such that
# t Q can be held with admissible forces (1 = the command is exactly at the limit,
# 2 = twice the command could be held; flrs_core.wrench_capacity, with the cones of
# the solver that answered: exact.cone_shift for "optimal" and "clarabel").  Computed
# only when the solver node's parameter report_capacity is true or a SolveGrasp
# request asks for it (it costs about one more solve); otherwise, and when it could
# not be computed, CAPACITY_NOT_COMPUTED (-1).  Nothing bounds it (e.g. no force
# ceilings): 1.7976931348623157e308, the largest float64, as for friction_margin; not
# even t = 0 can be held (a minimum grip that nothing balances): -1.7976931348623157e308.
float64 CAPACITY_NOT_COMPUTED=-1.0
float64 capacity -1.0

# True iff status == STATUS_CONVERGED.
bool converged

# One of the STATUS_* constants above.
uint8 status

# Human-readable reason for the status; for STATUS_INVALID_INPUT, why the command
# (command_stamp) or the geometry was rejected.
string message

# Solver that produced the forces ("flrs", "optimal", "clarabel", ...).
string method

# Internal-force updates (FLRS) or Newton / interior-point iterations (others).
uint32 iterations

# Solver wall time [s].
float64 solve_time

# |W F - Q| with force [N] and moment [N m] stacked.
float64 residual

# |F| over all contacts stacked [N].
float64 force_norm
