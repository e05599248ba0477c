# Parameters of the mapping node (python -m ntuhr_vision.mapping_node --ros-args --params-file mapping.yaml).
ntuhr_mapping:
  ros__parameters:
    resolution_m: 0.02
    width_m: 6.0
    height_m: 6.0
    origin_x_m: -3.0
    origin_y_m: -3.0
    frame_id: map
    camera_xyz_m: [0.0399, 0.03, 0.1515]  # left camera link in base_link [m] (URDF, neck at its standing pitch)
    camera_rpy_rad: [0.0, 0.4363, 0.0]    # 25 deg down
    obstacle_min_height_m: 0.03
    obstacle_max_height_m: 0.6
    max_range_m: 2.0
    pixel_stride: 4
    min_points_per_hit: 2               # an isolated wrong match raises no obstacle
    occupied_probability: 0.65          # reported occupied above this (0.8: two frames of evidence)
    publish_rate_hz: 1.0
    odom_tolerance_s: 0.1
    max_image_pixels: 4000000           # larger /depth images (and camera_info sizes) are refused [px]
    time_jump_tolerance_s: 1.0          # /odom stamps going back by more than this start a new time line [s]
    use_default_camera_info: false
