image: small_map.pgm
resolution: 0.05
origin: [0.0, 0.0]
negate: 0
occupied_thresh: 0.6
free_thresh: 0.2
mode: scale
