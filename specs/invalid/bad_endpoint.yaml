# expect: NS209 line 9
nspec: 1
name: endpoint
inputs:
  u: {value: 1}
ensembles:
  a: {n_neurons: 10, dimensions: 1}
connections:
  - {from: a, to: u}
