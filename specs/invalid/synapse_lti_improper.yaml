# expect: NS256 line 11
nspec: 1
name: syn
ensembles:
  a: {n_neurons: 10, dimensions: 1}
  b: {n_neurons: 10, dimensions: 1}
connections:
  - from: a
    to: b
    synapse:
      lti: {num: [1, 0, 0], den: [0.01, 1]}
