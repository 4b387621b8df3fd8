# expect: NS255 line 8
nspec: 1
name: syn
ensembles:
  a: {n_neurons: 10, dimensions: 1}
  b: {n_neurons: 10, dimensions: 1}
connections:
  - {from: a, to: b, synapse: {bandpass: 0.005}}
