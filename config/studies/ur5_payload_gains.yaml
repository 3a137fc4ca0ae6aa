# Which per-joint gains hold the UR5's whole payload range of ur5_payload.yaml? The two wrist
# joints that give up there (wrist_2, wrist_3: ur5_payload's joints figure) get more eta_sm,
# every other gain stays config/ur5.yaml's. Each gain pair meets the corners of the payload
# range: no part, 1, 2.5 and 5 kg with the centre of mass at each corner of the box of
# ur5_payload (x, y within 3 cm of the flange's axis, z from 0 to 5 cm out of it).
#   dsmc_study config/studies/ur5_payload_gains.yaml --output out/ur5_payload_gains
study: ur5_payload_gains
description: >
  eta_sm of wrist_2 and wrist_3 (joints 4 and 5) raised step by step, the other gains those of
  config/ur5.yaml, each pair against 32 parts at the corners of the payload range of
  ur5_payload.yaml.
base: ../ur5.yaml
grid:
  dsmc_controller.eta_sm[4]: [1.5, 4.0, 8.0]          # N m; config/ur5.yaml: 1.5
  dsmc_controller.eta_sm[5]: [0.04, 0.5, 1.0, 2.0]    # N m; config/ur5.yaml: 0.04
  dsmc_plant.payload_mass: [0.0, 1.0, 2.5, 5.0]       # kg (0: no part)
  dsmc_plant.payload_offset[0]: [-0.03, 0.03]         # m
  dsmc_plant.payload_offset[1]: [-0.03, 0.03]         # m
  dsmc_plant.payload_offset[2]: [0.0, 0.05]           # m
metrics: [max_abs_error, max_abs_torque, torque_total_variation]
joint_metrics: [max_abs_error, torque_total_variation]
chunk_size: 192
figures:
  - {kind: heatmap, metric: max_abs_error, x: 'dsmc_controller.eta_sm[5]',
     y: 'dsmc_controller.eta_sm[4]', file: ur5_payload_gains.png,
     title: 'ur5_payload_gains: worst max |e| over the 32 corner parts per gain pair'}
  - {kind: heatmap, metric: 'torque_total_variation[5]', x: 'dsmc_controller.eta_sm[5]',
     y: 'dsmc_controller.eta_sm[4]', reduce: mean, file: ur5_payload_gains_wrist3_variation.png}
  - {kind: boxplot, metric: max_abs_error, by: 'dsmc_controller.eta_sm[5]'}
