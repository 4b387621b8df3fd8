# expect: NS204 line 10
nspec: 1
name: transform
ensembles:
  a: {n_neurons: 10, dimensions: 2}
  b: {n_neurons: 10, dimensions: 3}
connections:
  - from: a
    to: b
    transform: [[1, 0], [0, 1]]
