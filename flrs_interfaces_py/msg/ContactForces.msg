# Contact forces that balance a commanded object wrench, with the solver's status.
# Only STATUS_CONVERGED means the forces are valid: W F = Q holds and every
# contact force lies in its friction cone. Any other status: do not apply them.

# No status has been set (message default); the forces are not valid.
uint8 STATUS_UNSET=0
# Solved: W F = Q and every contact in its friction cone; the forces are valid.
uint8 STATUS_CONVERGED=1
# Iteration limit reached before all contacts were in their cones; forces not valid.
uint8 STATUS_NOT_CONVERGED=2
# No contact forces exist that balance the wrench inside the cones; forces not valid.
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

# Contact forces in the object frame [N], one per contact, in the same order
# as the contacts of the geometry.
geometry_msgs/Vector3[] forces

# Per contact mu * f_n - |f_t| [N]; >= 0 inside the friction cone;
# 1.7976931348623157e308 (the largest float64) for bidirectional contacts, which
# have no cone. Same order as forces. No field of this message is ever NaN or inf.
float64[] friction_margin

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
