# ntuhr default bringup: the simulated NTUHR-II and the whole perception-planning loop.
# This file is also the schema of user configs (`ntuhr bringup --config my.yaml`): a user file
# may set any key shown here, and nothing else. Parameters are ROS parameters of each node.
startup_timeout_s: 60.0
stop_timeout_s: 8.0
nodes:
  sim:
    description: PyBullet simulation of NTUHR-II (clock, joint states, odometry, head stereo pair, walking)
    module: ntuhr_description.sim_node
    node_name: ntuhr_sim
    required: true
    max_restarts: 2
    restart_backoff_s: 1.0
    parameters: {}
  stereo:
    description: stereo matching (disparity, depth, points)
    module: ntuhr_vision.node
    node_name: ntuhr_stereo
    required: true
    max_restarts: 3
    restart_backoff_s: 1.0
    parameters: {}
  mapping:
    description: occupancy map from depth and odometry
    module: ntuhr_vision.mapping_node
    node_name: ntuhr_mapping
    required: true
    max_restarts: 3
    restart_backoff_s: 1.0
    parameters: {}
  planner:
    description: NF1 + RRT footstep planner (plan, footsteps)
    module: ntuhr_planning.node
    node_name: ntuhr_planner
    required: true
    max_restarts: 3
    restart_backoff_s: 1.0
    parameters: {}
  faces:
    description: multi-view face tracking and recognition
    module: ntuhr_faces.node
    node_name: ntuhr_faces
    required: false
    max_restarts: 3
    restart_backoff_s: 1.0
    parameters: {}
