# expect: NS204 line 8
nspec: 1
name: dims
ensembles:
  a: {n_neurons: 10, dimensions: 2}
  b: {n_neurons: 10, dimensions: 3}
connections:
  - {from: a, to: b}
