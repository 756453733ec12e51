# Parameters of flrs_ros load_generator_node (the seed's cfaload).
# The node reads this file as its defaults; command-line values override them, e.g.
#   load_generator_node --ros-args -p rate:=1000.0 -p sequence:=random -p count:=30000
/**:
  ros__parameters:
    rate: 100.0               # commands per second [Hz]
    sequence: planar          # planar (seed's 72) | random | csv
    count: 72                 # number of random wrenches (sequence: random)
    seed: 0                   # random seed (sequence: random)
    csv_path: ""              # fx,fy,fz,tx,ty,tz per row (sequence: csv)
    mode: topic               # topic (wrench -> contact_forces) | service (solve)
    repeat: 1                 # send the sequence this many times
    duration: 0.0             # > 0: cycle the sequence for this many seconds instead
    output: ""                # result CSV; empty: results/load_<time>.csv in the cwd
    frame_id: ""              # wrench frame_id; empty = the solver's geometry frame
    method: ""                # service mode: solver method; empty = solver's parameter
    discovery_timeout: 600.0  # [s] give up if no solver appears (a first start compiles)
    answer_timeout: 2.0       # [s] wait for trailing answers after the last command
    start_delay: 0.2          # [s] between discovery and the first command
    qos_depth: 1000           # history depth of the wrench publisher and answer subscription
    gap_timeout: 0.5          # [s] answered commands further apart = a gap (commands lost)
