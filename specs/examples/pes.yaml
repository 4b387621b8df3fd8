# PES learns a fixed linear map: post should come to equal -x.
nspec: 1
name: pes_linear
dt: 0.001
seed: 1
inputs:
  stim: {function: "[0.6 * sin(2 * pi * t), 0.6 * cos(2 * pi * 0.7 * t)]"}
ensembles:
  pre: {n_neurons: 200, dimensions: 2}
  post: {n_neurons: 200, dimensions: 2}
  error: {n_neurons: 200, dimensions: 2}  # nspec: ignore[W106]  post learns -stim, so post + stim stays small
connections:
  - {from: stim, to: pre}
  - from: pre
    to: post
    function: "[0, 0]"
    learning: {rule: pes, learning_rate: 1e-4, error: error, pre_synapse: 0.005}
  - {from: post, to: error}
  - {from: stim, to: error, transform: 1}
probes:
  post: {of: post, synapse: 0.01}
  error: {of: error, synapse: 0.01}
