# Host nodes, transforms of every shape, slices, same-step links and solver options.
nspec: 1
name: nodes
dt: 0.002
seed: 11
params: {k: 0.5}
inputs:
  wave: {function: "[sin(2 * pi * t), cos(2 * pi * t), 0.5]"}
  level: {value: 0.25}
nodes:
  relay: {dimensions: 3}
  total: {type: sum, dimensions: 3}
  shaped: {dimensions: 2, function: "tanh(2 * x)"}
ensembles:
  a: {n_neurons: 300, dimensions: 3, radius: 1.5}
  b: {n_neurons: 120, dimensions: 2}
  c: {n_neurons: 80, dimensions: 2}
outputs:
  result: {dimensions: 2}
connections:
  - {from: wave, to: relay, synapse: null}
  - {from: relay, to: a, synapse: {lowpass: 0.01}}
  - {from: relay, to: total, synapse: null}
  - {from: "a[0:2]", to: b, transform: [0.5, -0.5]}
  - {from: "a[0, 2]", to: shaped, transform: [[1, 0], [0, k]]}
  - {from: shaped, to: c, transform: {file: data/transforms.npz, key: rotate}}
  - {from: b, to: c, solver: {reg: 0.05, weights: true}}
  - {from: level, to: "c[1]", transform: -1, synapse: 0.02}
  - {from: c, to: result, solver: {method: lsqr}}
probes:
  total: {of: total}
  b_first: {of: "b[0]", synapse: 0.01}
  result: {of: result}
