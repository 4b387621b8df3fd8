# expect: NS204 line 8
nspec: 1
name: ragged_transform
ensembles:
  a: {n_neurons: 50, dimensions: 2}
  b: {n_neurons: 50, dimensions: 2}
connections:
  - {from: a, to: b, transform: [[1, 0], [1]]}
