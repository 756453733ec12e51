# Parameters of flrs_ros solver_node (see `solver_node --ros-args --params-file ...`).
# The node reads this file as its defaults; values given on the command line or in
# another params file override them.
/**:
  ros__parameters:
    # Solver: "flrs", "optimal", "clarabel" or "auto" (FLRS, then an exact fallback).
    method: auto
    # FLRS options (seed defaults).
    flrs:
      convergence_offset: 0.05  # [N]
      stability_offset: 0.0     # [N]
      max_iterations: 30
      extrapolate: true
      weighting: fuzzy          # fuzzy | analytic
      analytic_exponent: 1      # odd; n of eq. (A.7), 1 as f_sol.m's trial code
    # Exact solvers ("optimal", "clarabel").
    exact:
      cone_shift: 0.0           # [N] inward cone apex shift
      weights: [0.0]            # [0.0] = solver default; else one weight > 0 per contact
      warm_start: true          # optimal: start from the previous solve's dual multiplier
      max_iterations: 50        # optimal: Newton iteration cap
    # Output stream [Hz]; read only.
    publish_rate: 100.0
    marker_rate: 10.0
    diagnostics_rate: 1.0
    # A command older than this [s] is answered with STATUS_STALE_COMMAND (0 = never).
    command_timeout: 0.5
    # Answer every wrench as it arrives (no command superseded unanswered); false = only
    # the timer answers, at publish_rate, the latest command.
    answer_every_command: true
    # Depth of the reliable wrench queue; read only.  100 = 100 ms of commands at 1 kHz, so
    # that answer_every_command answers every command across a brief stall of the node.
    command_queue_depth: 100
    # Geometries with more contacts are rejected.
    max_contacts: 64
    # Arrow length per newton for contact_markers [m/N].
    marker_force_scale: 0.25
    # Default geometry: the seed's three-contact unit sphere, contacts at
    # (az, el) = (90, 0), (0, -90), (-90, 0) deg, inward normals, mu = 0.4.
    geometry:
      frame_id: object
      positions: [1.0, 0.0, 0.0,   0.0, -1.0, 0.0,   -1.0, 0.0, 0.0]
      normals:   [-1.0, 0.0, 0.0,  0.0, 1.0, 0.0,    1.0, 0.0, 0.0]
      friction: [0.4]
      engagement: [1.0, 1.0, 1.0]
      bidirectional: [false, false, false]
