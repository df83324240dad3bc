# The SPRBM graph's parameters: every node takes this file (start_graph.sh passes it to each;
# by hand: <node> --ros-args --params-file config/sprbm.yaml [-r __node:=joint_controller_<j>]: a
# joint controller named so controls joint <j>, unless its own `joint` parameter says otherwise).
# The /** section holds the keys the graph shares (sprbm_sim.ros.topics.SHARED_PARAMETERS: a node
# ignores those it does not use); a section per node its own. The sections match in any
# namespace (/**/<node>). `ros2 param describe <node> <name>` says what each one does.
/**:
  ros__parameters:
    dt: 0.001                 # the step and control period, s
    duration: 20.0            # the scenario's simulated length, s
    law: rft                  # the controller (python -m sprbm_control.registry lists them)
    model_file: ""            # empty: the package's model (sprbm_sim/sprbm.yaml)
    record: false             # true when a recorder is part of the graph (start it with a bag_path)
    failed_motors: [""]       # e.g. ["C2"]
    gains_file: ""            # the controllers' gains (sprbm-experiment tune); empty: the defaults
    mass_ratio: 0.8333333333333334    # the nominal model's masses over the plant's (the model error)
/**/simulator:
  ros__parameters:
    command_timeout: 2.0      # wall s without a step's torques before the safe policy
    marker_rate: 50.0         # Hz of simulated time, 0: no markers
    progress_every: 5.0       # wall s between progress lines
    frame_prefix: ""          # a prefix of the TF frames (two robots in one TF tree)
/**/recorder:
  ros__parameters:
    flush_period: 0.5         # wall s between flushes (what a killed recorder can lose)
