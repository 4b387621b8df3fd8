# The shape of the rover system: cameras into a spiking vision stack, NEF
# ensembles computing the control law, robot actuators, and target options.
nspec: 1
name: rover_sketch
dt: 0.001
seed: 0
params: {k_a: 1.0, k_p: 1.0}
robot:
  mjcf: data/cart.xml
  substeps: 2
  task: {type: rover_target, reach_distance: 0.2, min_distance: 1.0, max_distance: 2.5,
         steering_joint: steer, steer_actuator: steer_motor, drive_actuator: drive_motor}
  controller: {type: ideal_rover, k_a: 1.0, k_p: 1.0,
               steering_joint: steer, steer_actuator: steer_motor, drive_actuator: drive_motor}
  sensors:
    steer_q: {joint: steer, quantity: qpos}
    speed: {joint: [left_wheel, right_wheel], quantity: qvel}
    gyro: {sensor: chassis_gyro, dimensions: 3}
    chassis_pos: {body: chassis, quantity: xpos}
    target_pos: {body: target, quantity: xpos, frame: chassis}
    cams: {cameras: [front, left], size: [16, 16]}
  actuators:
    steer_motor: {actuator: steer_motor}
    drive_motor: {actuator: drive_motor}
layers:
  vision:
    input: cams
    weights: data/vision_small.npz
    layout: channels_last
    neuron: {type: loihi_spiking_relu}
    scale_firing_rates: 400
    bias: false
    stack:
      - {type: conv2d, filters: 3, kernel: 1}
      - {type: conv2d, filters: 8, kernel: 4, strides: 2}
      - {type: avg_pool2d, pool: 2}
      - {type: flatten}
      - {type: dense, units: 32}
      - {type: dense, units: 2, neuron: null}
ensembles:
  accel: {n_neurons: 400, dimensions: 2, max_rates: {uniform: [175, 220]}}  # nspec: ignore[W112] (snaps to 200, 167 Hz)
  steer: {n_neurons: 400, dimensions: 3, radius: 1.414}  # nspec: ignore[W112] (as the paper: lif on loihi)
connections:
  - {from: vision, to: accel, synapse: 0.05}
  - {from: vision, to: "steer[1:3]", synapse: 0.05}
  # the same synapse as the vision input: a Loihi block has one input filter
  - {from: steer_q, to: "steer[0]", synapse: 0.05}
  - {from: accel, to: drive_motor, function: "k_a * minimum(norm(x), 1)", synapse: 0.1}
  # targets lie ahead, so arctan2 never meets its jump at +-pi behind the rover
  - {from: steer, to: steer_motor, function: "k_p * (arctan2(-x[1], x[2]) - x[0])", synapse: 0.025}  # nspec: ignore[W101]
probes:
  vision: {of: vision, synapse: 0.05}
  steer_cmd: {of: steer_motor}
targets:
  cpu: {dtype: float32}
  torch: {dtype: float32, device: cpu, batch: 4}
  loihi: {profile: loihi1, allocator: first_fit, chip_connections: decode_neurons,
          on_host: [vision.layer0]}   # as the paper: the 1x1 "pixels -> spikes" conv on the host
