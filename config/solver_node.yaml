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
      max_iterations: 100       # optimal: Newton iteration cap
    # Output stream [Hz]; read only.
    publish_rate: 100.0
    marker_rate: 10.0
    diagnostics_rate: 1.0
    # Configure and activate at start, as an unmanaged node; false = stay unconfigured
    # until a lifecycle manager calls change_state (configure, activate); read only.
    autostart: true
    # A command older than this [s] by its header.stamp (a zero stamp: since it was
    # received) is answered with STATUS_STALE_COMMAND (0 = never).
    command_timeout: 0.5
    # A stamp more than this [s] ahead of the node's clock means the clocks disagree: such
    # a command is timed from its receipt (and the diagnostics say so).
    clock_tolerance: 0.1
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
    # Also compute ContactForces.capacity (the largest multiple of the command the grasp
    # can hold) for every solve: about one more solve each.  false: capacity is -1
    # (CAPACITY_NOT_COMPUTED).  A SolveGrasp request can ask for it on its own.
    report_capacity: false
    # Default geometry: the seed's three-contact unit sphere, contacts at
    # (az, el) = (90, 0), (0, -90), (-90, 0) deg, inward normals, mu = 0.4.
    geometry:
      frame_id: object
      positions: [1.0, 0.0, 0.0,   0.0, -1.0, 0.0,   -1.0, 0.0, 0.0]
      normals:   [-1.0, 0.0, 0.0,  0.0, 1.0, 0.0,    1.0, 0.0, 0.0]
      friction: [0.4]
      engagement: [1.0, 1.0, 1.0]
      bidirectional: [false, false, false]
      # The contact model (Contact.msg): one value for every contact, or one per contact.
      names: [""]                   # [""] = unnamed; else one unique name per contact
      min_normal_force: [0.0]       # [N] grip each contact must apply (0 = none)
      max_normal_force: [0.0]       # [N] ceiling; 0 = NO CEILING (YAML cannot be relied
                                    # on to carry an infinity)
      torsional_friction: [0.0]     # [m] soft finger |tau| <= gamma f_n; 0 = point contact
    # QoS overrides (read only; fully qualified topic names, namespace included), e.g. to
    # match a best-effort teleop:
    # qos_overrides:
    #   /wrench:
    #     subscription:
    #       reliability: best_effort
