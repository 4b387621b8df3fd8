# Every neuron type and every way of giving neuron parameters.
nspec: 1
name: neurons
dt: 0.001
seed: 7
inputs:
  ramp: {function: "2 * (t % 1) - 1"}
  bias: {value: [0.2, -0.1]}
ensembles:
  lif:
    n_neurons: 50
    dimensions: 1
    neuron: {type: lif, tau_rc: 0.02, tau_ref: 0.002}
    max_rates: {uniform: [200, 400]}
    intercepts: {uniform: [-1, 0.9]}
    encoders: {sphere: scattered}
    eval_points: {ball: scattered}
    n_eval_points: 1000
  lif_rate:
    n_neurons: 50
    dimensions: 1
    neuron: lif_rate
    intercepts: {triangular: [-0.9, 0.3, 0.9]}
    encoders: {sphere: random}
    eval_points: {ball: random}
  relu:
    n_neurons: 4
    dimensions: 1
    neuron: relu
    max_rates: {choice: [100, 150, 200]}
    intercepts: [-0.5, -0.1, 0.1, 0.5]
    encoders: [[1], [-1], [1], [-1]]
  spiking_relu:  # nspec: ignore[W102,W103]  five eval points: each neuron is on or off at all of them
    n_neurons: 30
    dimensions: 2
    neuron: spiking_relu
    max_rates: 250
    encoders: {file: data/encoders_30x2.npy}
    eval_points: {choice: [[0.5, 0.5], [-0.5, 0.5], [0.5, -0.5], [-0.5, -0.5], [0, 0]]}
  loihi_lif:
    n_neurons: 50
    dimensions: 2
    neuron: {type: loihi_lif, tau_rc: 0.02, tau_ref: 0.001}
    max_rates: {uniform: [100, 120]}
    intercepts: {uniform: [-1, 0.5]}
    eval_points: {file: data/points.npz, key: eval_points}
  loihi_spiking_relu:
    n_neurons: 50
    dimensions: 1
    neuron: loihi_spiking_relu
    max_rates: {uniform: [100, 120]}
    intercepts: {file: data/points.npz, key: intercepts}
connections:
  - {from: ramp, to: lif}
  - {from: ramp, to: lif_rate}
  - {from: ramp, to: relu}
  - {from: bias, to: spiking_relu}
  - {from: bias, to: loihi_lif}
  - {from: ramp, to: loihi_spiking_relu}
probes:
  lif_voltage: {of: lif, kind: voltage}
  lif_rate_out: {of: lif_rate, synapse: 0.01}
  relu_input: {of: relu, kind: input}
  spiking_relu_out: {of: spiking_relu, synapse: {lowpass: 0.01}}
  loihi_lif_out: {of: loihi_lif, synapse: 0.01}
  loihi_spiking_relu_spikes: {of: loihi_spiking_relu, kind: spikes}
