# ntuhr bringup --config report: the NTUHR report's methods as it writes them (docs/report.md),
# as overrides of default.yaml (validated by the same schema). Everything not listed here
# stays at the adapted default.
nodes:
  planner:
    parameters:
      # the report's U: the three arcs {(2.0, 0), (1.4, +-pi/6)} x 0.06 m, no turning in place
      controls: report
      # the report's footstep generator (steps 1-8): L_max1 / theta_max1 the upper bounds,
      # short segments merged up to L_max2 / theta_max2, long ones cut exactly at L_max1
      footstep_mode: report
      step_max1_m: 0.08
      step_max2_m: 0.06
      turn_max1_rad: 0.35
      turn_max2_rad: 0.2
  stereo:
    parameters:
      # section 3 as written (ntuhr_vision.report_asw): 32x32 support at 320x240, gamma 10, a
      # colour raw cost, ordering and one-to-one uniqueness, photometric / chromatic limits.
      # Seconds of CPU per 320x240 pair (docs/vision.md): /depth comes at a fraction of the
      # camera rate and the node reports the pairs it drops as busy on /diagnostics
      method: report
  faces:
    parameters:
      # section 4 (PipelineConfig.report(), docs/faces.md "Report mode"): Multi-CAMSHIFT step 4
      # discards a lost member's position, size and velocity; no elliptical head refinement
      # and no online skin adaptation (both additions of ours)
      divergence: report
      head_refine: false
      adapt_skin: 0.0
      # the report-kind face model (trained from $NTUHR_DATA on first use, cached beside the
      # default one): face / non-face by grey-pattern eigenfaces + SVM, identity eigenfaces of
      # background-masked crops + SVM (docs/faces.md "Report mode")
      model_path: report
