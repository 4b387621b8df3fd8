# The fully spiking rover: the four cameras (32x32 each, tiled 32x128x3 as front,
# left, back, right) feed a spiking vision stack that estimates the target's
# (x, y) / pi in the rover frame; its output, filtered with tau = 0.05 s, drives
# the same two NEF ensembles as rover_nef (REFERENCE.md section 3). No ground
# truth of the target enters the network: the only sensors are the cameras and
# the steering angle q.
#
# Train vs run: the stack declares the neuron it runs with, loihi_spiking_relu
# (spiking ReLU with Loihi's rate curve), and scale_firing_rates 400. `nspec train`
# trains the same stack in rate mode: each neuron layer is that neuron's exact rate
# curve G(400 x) / 400 (ReLU-like below ~200 Hz) with a smooth surrogate gradient,
# so the trained weights run unchanged with spiking neurons on cpu/torch/loihi.
# The weights (specs/rover/vision.npz) and the commands that make them are in
# README.md.
nspec: 1
name: rover_full
dt: 0.001
seed: 0
params: {k_a: 1.0, k_p: 10.0, c_x: 0.41, c_y: -0.14, rho: 0.55, w: 0.5}  # the law's (rover.py's TURNING_CIRCLE)
robot:
  mjcf: rover.xml
  substeps: 2
  task: {type: rover_target, reach_distance: 0.2, min_distance: 1.0, max_distance: 2.5, law: turning_circle}
  sensors:
    steer_q: {joint: steering_wheel, quantity: qpos}
    # 50 frames a second (README.md: why), held between renders
    cams: {cameras: [front, left, back, right], size: [32, 32], fps: 50}
  actuators:
    steer_motor: {actuator: steer}
    drive_motor: {actuator: drive}
layers:
  vision:
    input: cams
    weights: vision.npz
    layout: channels_last
    neuron: {type: loihi_spiking_relu}
    scale_firing_rates: 400
    bias: false
    stack:
      - {type: conv2d, filters: 3, kernel: 1}             # pixels -> spikes
      - {type: conv2d, filters: 16, kernel: 10, strides: 5}
      - {type: flatten}
      - {type: dense, units: 200}
      - {type: dense, units: 100}
      - {type: dense, units: 2, neuron: null}             # (x, y) / pi, linear readout
ensembles:
  accel: {n_neurons: 4096, dimensions: 2, max_rates: {uniform: [175, 220]}}
  steer: {n_neurons: 4096, dimensions: 3, radius: 1.414, max_rates: {uniform: [175, 220]}}
connections:
  # accel sees (x, y) / pi as the vision net gives it; steer sees (q, x, y) in metres, as in rover_nef
  - {from: vision, to: accel, synapse: 0.05}
  - {from: vision, to: "steer[1:3]", transform: 2 * pi, synapse: 0.05}
  # the same filter as the vision input: a Loihi block has one input filter (NS401 otherwise)
  - {from: steer_q, to: "steer[0]", synapse: 0.05}
  - {from: accel, to: drive_motor, function: "k_a * minimum(pi * norm(x), 1)", synapse: 0.1}
  # the turning_circle law: the angle to the target, gated by its distance from the centre of the
  # full-lock turn on its side (straight on near it, README.md); steer holds (x, y) * 2 in
  # metres (its near field spread over the radius, so that the gate decodes); targets behind
  # the rover put arctan2 near its jump at +-pi, where the motor saturates anyway
  - {from: steer, to: steer_motor, function: "(1 + tanh((sqrt(square(abs(x[1]) / 2 - c_x) + square(x[2] / 2 - c_y)) / rho - 1) / w)) / 2 * arctan2(-x[1], x[2]) - x[0]", transform: k_p, synapse: 0.025}  # nspec: ignore[W101]
targets:
  # as the paper's rover: the first 1x1 convolution ("pixels -> spikes") runs on the host, which sends its
  # spikes to the rest of the vision stack on the chip (without this, the chip takes the pixels as on/off spikes)
  loihi: {on_host: [vision.layer0]}
probes:
  vision: {of: vision, synapse: 0.05}
  drive_cmd: {of: drive_motor}
  steer_cmd: {of: steer_motor}
