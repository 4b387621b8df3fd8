# An adaptive-arm style ensemble: host state projected onto the 13-D hypersphere,
# PES learning driven by a host-supplied error, output read back by the host.
nspec: 1
name: arm_adapt
dt: 0.001
seed: 0
params: {kappa: 1e-4}
inputs:
  state: {host: 12}
  ctrl_error: {host: 6}
ensembles:
  adapt:
    n_neurons: 1000
    dimensions: 12
    input_projection:
      type: hypersphere
      means: [0, 1.5, 1.5, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      scales: [3.14, 1.5, 1.5, 3.14, 3.14, 3.14, 2, 2, 2, 2, 2, 2]
    encoders: {sphere: scattered}
    intercepts: {triangular: [0.3, 0.6, 0.9]}
    max_rates: {uniform: [200, 400]}
    eval_points: {sphere: scattered}
outputs:
  u_adapt: {dimensions: 6}
connections:
  - {from: state, to: adapt, synapse: null}
  - from: adapt
    to: u_adapt
    function: "[0, 0, 0, 0, 0, 0]"
    synapse: null
    learning: {learning_rate: kappa, error: ctrl_error}
probes:
  u: {of: u_adapt}
