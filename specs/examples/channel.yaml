# Communication channel: a 1 Hz sine through two 100-neuron LIF ensembles.
nspec: 1
name: channel
dt: 0.001
seed: 0
inputs:
  u: {function: "sin(2 * pi * t)"}
ensembles:
  a: {n_neurons: 100, dimensions: 1}
  b: {n_neurons: 100, dimensions: 1}
connections:
  - {from: u, to: a}
  - {from: a, to: b}
probes:
  a_out: {of: a, synapse: 0.01}
  b_out: {of: b, synapse: 0.01}
  b_spikes: {of: b, kind: spikes}
