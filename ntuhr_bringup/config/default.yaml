# ntuhr default bringup: the simulated NTUHR-II and the whole perception-planning loop.
# This file is also the schema of user configs (ntuhr bringup --config my.yaml): a user file may
# set any key shown here and nothing else; parameters are the nodes' ROS parameters (see docs/).
startup_timeout_s: 60.0
stop_timeout_s: 8.0
# a node up this long since its last start has its restart count cleared: max_restarts bounds
# a crash loop, not the number of outside kills over a long run
restart_budget_reset_s: 30.0
nodes:
  sim:
    description: PyBullet simulation of NTUHR-II (clock, IMU, encoders, sole forces, ground truth, head stereo pair, walking)
    module: ntuhr_description.sim_node
    node_name: ntuhr_sim
    required: true
    max_restarts: 2
    restart_backoff_s: 1.0
    parameters:
      camera_rate_hz: 10.0
      clock_rate_hz: 20.0
      face_images:
      - ''
      face_poses:
      - 0.0
      face_width_m: 0.2
      feedback: estimated
      joint_command_max_velocity: 1.0
      joint_state_rate_hz: 100.0
      imu_rate_hz: 200.0
      gyro_noise_rad_s: 0.002
      gyro_bias_rad_s: 0.003
      accel_noise_m_s2: 0.03
      accel_bias_m_s2: 0.05
      encoder_counts_per_rev: 4096
      encoder_noise_rad: 0.0
      force_noise_n: 0.1
      sensor_seed: 0
      map_file: package://ntuhr_description/worlds/default.yaml
      map_topic: ''
      max_footsteps: 1000
      max_joint_command_points: 1000
      max_map_cells: 4000000
      ground_truth_rate_hz: 50.0
      real_time: true
      render_process: true
      render_processes: 2
      renderer: composite       # the floor drawn in compiled code, the rest by TinyRenderer (tiny: TinyRenderer for all)
      solver_iterations: 30
      start_x: 0.0
      start_y: 0.0
      start_yaw: 0.0
      step_period_s: 0.4
      swing_height_m: 0.02
      torso_mass_scale: 1.0
      world_seed: 0
  state:
    description: state estimation (leg odometry + IMU) -> /odom, and the transform tree (/tf, /tf_static, /robot_description)
    module: ntuhr_description.state_node
    node_name: ntuhr_state
    required: true
    max_restarts: 3
    restart_backoff_s: 1.0
    parameters:
      base_frame: base_link
      bias_gain: 1.0
      checkpoint_dir: ''
      checkpoint_max_age_s: 30.0
      checkpoint_period_s: 0.5
      contact_force_n: 3.0
      leg_gain: 10.0
      leg_tilt: true
      map_frame: map
      model: ntuhr2
      odom_frame: odom
      odom_rate_hz: 50.0
      reset_topic: /ntuhr_sim/last_reset
      start_x: 0.0
      start_y: 0.0
      start_yaw: 0.0
      switch_margin_n: 2.0
      tf_rate_hz: 50.0
      tilt_bias_gain: 0.01
      tilt_gain: 0.1
      time_jump_tolerance_s: 1.0
      use_sim_time: true
  stereo:
    description: stereo matching (disparity, depth, points)
    module: ntuhr_vision.stereo_node
    node_name: ntuhr_stereo
    required: true
    max_restarts: 3
    restart_backoff_s: 1.0
    parameters:
      aggregation: recursive
      depth_from_filled: false
      fill_occlusions: true
      levels: 0
      lr_mode: shift
      max_age_s: 0.0
      max_depth_m: 5.0
      max_image_pixels: 4000000
      method: asw
      min_disparity: 0
      num_disparities: 64
      optical_frame: ''
      points_stride: 2
      rectify: calibration
      sync_tolerance_s: 0.005
      time_jump_tolerance_s: 1.0
      uniqueness: 0.15
      use_default_camera_info: false
      use_sim_time: true
  mapping:
    description: occupancy map from depth and odometry
    module: ntuhr_vision.mapping_node
    node_name: ntuhr_mapping
    required: true
    max_restarts: 3
    restart_backoff_s: 1.0
    parameters:
      camera_rpy_rad:
      - 0.0
      - 0.4363
      - 0.0
      camera_xyz_m:
      - 0.0399
      - 0.03
      - 0.1515
      frame_id: map
      height_m: 6.0
      max_image_pixels: 4000000
      max_range_m: 1.6
      min_points_per_hit: 3
      obstacle_max_height_m: 0.6
      obstacle_min_height_m: 0.05
      occupied_probability: 0.8
      odom_tolerance_s: 0.1
      origin_x_m: -3.0
      origin_y_m: -3.0
      pixel_stride: 4
      publish_rate_hz: 1.0
      resolution_m: 0.02
      time_jump_tolerance_s: 1.0
      use_default_camera_info: false
      width_m: 6.0
      use_sim_time: true
  planner:
    description: NF1 + RRT footstep planner (plan, footsteps)
    module: ntuhr_planning.planner_node
    node_name: ntuhr_planner
    required: true
    max_restarts: 3
    restart_backoff_s: 1.0
    parameters:
      arrival_tolerance_m: 0.1
      clear_robot_footprint: true
      controls: robot
      foot_separation_m: 0.08
      footprint_radius_m: 0.12
      footstep_mode: adapted
      goal_bias: -1.0
      goal_search_radius_m: 0.1
      goal_tolerance_m: 0.1
      map_frame: map
      max_inflation_cells: 100
      max_map_cells: 4000000
      metric: nf
      min_map_resolution_m: 0.005
      odom_is_map: true
      random_control_probability: 0.0
      replan_when_invalid_only: true
      seed: 0
      sole_length_m: 0.1
      sole_width_m: 0.06
      step_max1_m: 0.06
      step_max2_m: 0.08
      stop_to_replan: true
      time_jump_tolerance_s: 1.0
      time_limit_s: 2.0
      turn_in_place: true
      turn_max1_rad: 0.2
      turn_max2_rad: 0.35
      unknown_is_free: true
      use_sim_time: true
  faces:
    description: multi-view face tracking and recognition
    module: ntuhr_faces.faces_node
    node_name: ntuhr_faces
    required: false
    max_restarts: 3
    restart_backoff_s: 1.0
    parameters:
      adapt_skin: 0.1
      background_alpha: 0.02
      background_frames: 0
      classify_every: 3
      confirm_votes: 2
      detect_threshold: 96
      divergence: keep
      enrol_crops: 8
      enrol_name: ''
      face_threshold: -0.25
      # the people of the default world (ntuhr_description/worlds/default.yaml), enrolled from
      # photos other than the ones the world shows; skipped when $NTUHR_DATA is absent
      gallery:
      - 'caltech_215=data://faces/caltech101/Faces_easy/image_{0215..0238}.jpg'
      - 'caltech_286=data://faces/caltech101/Faces_easy/image_{0286..0288}.jpg'
      - 'caltech_286=data://faces/caltech101/Faces_easy/image_{0290..0300}.jpg'
      head_refine: false
      identity_margin: 0.3
      image_topic: /stereo/left/image_raw
      max_faces: 6
      max_image_pixels: 4000000
      max_missed_frames: 8
      min_blob_area_px: 60
      min_density: 0.1
      model_path: ''
      optical_frame: ''
      publish_image: true
      pyramid_levels: 1
      vote_frames: 7
      use_sim_time: true

