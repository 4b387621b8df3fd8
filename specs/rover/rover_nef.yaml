# The rover driven by NEF ensembles that compute the control law from the
# ground-truth target position in the rover frame (the body sensor target_pos),
# filtered with tau = 0.05 s as the vision output of rover_full will be.
# REFERENCE.md section 3:
#   u_accel = k_a min(||(x*, y*)||, 1)     u_steer = k_p (arctan2(-x*, y*) - q)
# accel sees (x*, y*) / pi (the vision net's units, within its radius for targets
# up to pi m away); steer sees (q, x*, y*) in metres, so that close targets stay
# away from arctan2's singularity at the origin. steer decodes the unscaled angle
# error and k_p is applied as a transform; the actuator's ctrl range saturates it.
# Decoding the clipped law directly, clip(k_p (...), -1, 1), is much worse (the
# rover orbits targets it cannot turn tightly enough for).
nspec: 1
name: rover_nef
dt: 0.001
seed: 0
params: {k_a: 1.0, k_p: 10.0, c_x: 0.41, c_y: -0.14, rho: 0.55, w: 0.5}  # the law's (rover.py's TURNING_CIRCLE)
robot:
  mjcf: rover.xml
  substeps: 2
  task: {type: rover_target, reach_distance: 0.2, min_distance: 1.0, max_distance: 2.5, law: turning_circle}
  sensors:
    steer_q: {joint: steering_wheel, quantity: qpos}
    target_pos: {body: target, quantity: xpos, frame: chassis}
  actuators:
    steer_motor: {actuator: steer}
    drive_motor: {actuator: drive}
ensembles:
  accel: {n_neurons: 4096, dimensions: 2, max_rates: {uniform: [175, 220]}}
  steer: {n_neurons: 4096, dimensions: 3, radius: 1.414, max_rates: {uniform: [175, 220]}}
connections:
  - {from: "target_pos[0:2]", to: accel, transform: 0.3183, synapse: 0.05}
  - {from: "target_pos[0:2]", to: "steer[1:3]", transform: 2, synapse: 0.05}
  # the same filter as the target input: a Loihi block has one input filter (NS401 otherwise)
  - {from: steer_q, to: "steer[0]", synapse: 0.05}
  - {from: accel, to: drive_motor, function: "k_a * minimum(pi * norm(x), 1)", synapse: 0.1}
  # the turning_circle law: the angle to the target, gated by its distance from the centre of the
  # full-lock turn on its side (straight on near it, README.md); steer holds (x, y) * 2 in
  # metres (its near field spread over the radius, so that the gate decodes); targets behind
  # the rover put arctan2 near its jump at +-pi, where the motor saturates anyway
  - {from: steer, to: steer_motor, function: "(1 + tanh((sqrt(square(abs(x[1]) / 2 - c_x) + square(x[2] / 2 - c_y)) / rho - 1) / w)) / 2 * arctan2(-x[1], x[2]) - x[0]", transform: k_p, synapse: 0.025}  # nspec: ignore[W101]
probes:
  drive_cmd: {of: drive_motor}
  steer_cmd: {of: steer_motor}
