# The UR5 of config/ur5.yaml (law (28), gains per joint, Ts = 1 ms, 12 s, the part picked up at
# tool0 at t = 6 s) over 1,000 parts instead of its one 2 kg part: a mass from 0 to 5 kg (the
# UR5's rated payload) with its centre of mass up to 3 cm off the flange's axis and up to 5 cm
# out along it. Which payloads do the shipped gains hold within 0.05 rad, and which joint
# gives up first? docs/studies.md has the answer.
#   dsmc_study config/studies/ur5_payload.yaml --output out/ur5_payload
study: ur5_payload
description: >
  The model-free DSMC (28) on the UR5 at the gains of config/ur5.yaml, with a part of 0 to 5 kg
  picked up at the tool (tool0) at t = 6 s, its centre of mass drawn within a few centimetres
  of the flange.
base: ../ur5.yaml
monte_carlo:
  draws: 1000
  seed: 2027
  parameters:
    dsmc_plant.payload_mass: {uniform: [0.0, 5.0]}          # kg
    dsmc_plant.payload_offset[0]: {uniform: [-0.03, 0.03]}  # m, across the flange (tool0 x)
    dsmc_plant.payload_offset[1]: {uniform: [-0.03, 0.03]}  # m, across the flange (tool0 y)
    dsmc_plant.payload_offset[2]: {uniform: [0.0, 0.05]}    # m, out of the flange (tool0 z)
metrics: [max_abs_error, max_abs_error_after_change, rms_error_after_change, max_abs_torque,
          torque_total_variation, fraction_sigma_within_epsilon]
joint_metrics: [max_abs_error, max_abs_torque]   # which joint: columns max_abs_error[0..5]
chunk_size: 250
figures:
  - {kind: scatter, metric: max_abs_error, x: dsmc_plant.payload_mass,
     file: ur5_payload_max_error.png,
     title: 'ur5_payload: max |e| over all joints against the part (law (28), shipped gains)'}
  - {kind: joints, metric: max_abs_error, x: dsmc_plant.payload_mass,
     file: ur5_payload_joint_errors.png}
  - {kind: joints, metric: max_abs_torque, x: dsmc_plant.payload_mass,
     file: ur5_payload_joint_torques.png}
  - {kind: histogram, metric: max_abs_error}
