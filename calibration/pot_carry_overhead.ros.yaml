image_width: 640
image_height: 480
camera_name: overhead
camera_matrix:
  rows: 3
  cols: 3
  data: [579.4140317843518, 0.0, 319.5692913403236, 0.0, 579.4300025647754, 239.31453721887004, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.00013786951600637255, 0.00026495741474107245, -5.506963138086666e-05, 0.00011240825991173077, 0.0008440753509700408]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [579.4140317843518, 0.0, 319.5692913403236, 0.0, 0.0, 579.4300025647754, 239.31453721887004, 0.0, 0.0, 0.0, 1.0, 0.0]
