# Lambda of eq. (8) by epsilon of eq. (17) for the model-free DSMC (28), at Ts = 0.1 ms and
# Ts = 1 ms: the paper's scenario (config/paper.yaml, payload change at t = 6 s) on a grid.
#   dsmc_study config/studies/lambda_epsilon_grid.yaml --output out/lambda_epsilon_grid
study: lambda_epsilon_grid
description: >
  Which Lambda and epsilon give the smallest worst-case tracking error, at the paper's sample
  time and at a ros2_control rate of 1 kHz? sample_time sets both nodes.
base: ../paper.yaml
grid:
  dsmc_plant.sample_time: [0.0001, 0.001]                       # s
  dsmc_controller.lambda: [-0.9, -0.7, -0.5, -0.3, -0.1, 0.0, 0.2, 0.5, 0.8]
  dsmc_controller.epsilon: [0.01, 0.03, 0.1, 0.3]               # rad
metrics: [max_abs_error, rms_error, rms_error_after_change, torque_total_variation,
          max_abs_torque, fraction_sigma_within_epsilon, itae]
chunk_size: 40
figures:
  - {kind: heatmap, metric: max_abs_error, x: dsmc_controller.lambda,
     y: dsmc_controller.epsilon, panels: dsmc_plant.sample_time}
  - {kind: heatmap, metric: torque_total_variation, x: dsmc_controller.lambda,
     y: dsmc_controller.epsilon, panels: dsmc_plant.sample_time}
