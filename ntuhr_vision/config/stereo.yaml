# Parameters of the stereo node (python -m ntuhr_vision.stereo_node --ros-args --params-file stereo.yaml).
# Defaults as shipped; every parameter is described by `ros2 param describe /ntuhr_stereo <name>`.
ntuhr_stereo:
  ros__parameters:
    method: asw                 # asw (the report's colour-weighted pipeline) | sgbm (OpenCV)
    aggregation: recursive      # recursive | guided | exact (slow, reference only)
    num_disparities: 64         # [px]: 0.26 m is the nearest depth at 320x240, B = 6 cm
    min_disparity: 0            # [px]
    levels: 0                   # winner-update candidate search, SAD block 2**levels px; 0 = full search
    lr_mode: shift              # shift (cheap) | mirror (right view matched on its own)
    uniqueness: 0.15            # best cost below runner-up * 0.85: nothing nearer than the search range is invented
    fill_occlusions: true       # /disparity: occluded and mismatched pixels filled
    depth_from_filled: false    # /depth, /points: checked matches only (NaN elsewhere)
    max_depth_m: 5.0
    points_stride: 2
    sync_tolerance_s: 0.005     # left/right stamps further apart are not a pair
    max_age_s: 0.0              # > 0: drop pairs older than this w.r.t. the node clock
    max_image_pixels: 4000000   # larger images (and camera_info sizes) are refused [px]
    time_jump_tolerance_s: 1.0  # an image stamped this much before the last pair starts a new time line [s]
    rectify: calibration        # calibration | vertical_offset | none
    use_default_camera_info: false
    optical_frame: ""           # empty: the left image's frame_id
