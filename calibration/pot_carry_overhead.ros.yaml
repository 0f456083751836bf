image_width: 640
image_height: 480
camera_name: overhead
camera_matrix:
  rows: 3
  cols: 3
  data: [579.4188667663018, 0.0, 319.4673073686414, 0.0, 579.4367013328225, 239.36450158796063, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.00018453179648192364, -0.0021364413312735934, -3.869623095099346e-05, 4.867677655131579e-05, 0.005285859115468689]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [579.4188667663018, 0.0, 319.4673073686414, 0.0, 0.0, 579.4367013328225, 239.36450158796063, 0.0, 0.0, 0.0, 1.0, 0.0]
