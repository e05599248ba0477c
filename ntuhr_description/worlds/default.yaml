image: default.pgm
resolution: 0.05
origin: [-3.0, -3.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
# face billboards (ntuhr sim): the panel's centre x, y, z [m], the way the photo faces [rad],
# its width [m] and who it shows (the truth tests compare /faces with)
faces:
- {name: caltech_215, image: data://faces/caltech101/Faces_easy/image_0239.jpg, x: 1.3, y: 0.45, z: 0.18, yaw: -2.8083, width_m: 0.28}
- {name: caltech_286, image: data://faces/caltech101/Faces_easy/image_0289.jpg, x: 1.3, y: -0.45, z: 0.18, yaw: 2.8083, width_m: 0.28}
