# expect: NS214 line 13
nspec: 1
name: weights_into_projection
ensembles:
  a: {n_neurons: 20, dimensions: 2}
  b:
    n_neurons: 20
    dimensions: 2
    input_projection: {type: hypersphere}
connections:
  - from: a
    to: b
    solver: {weights: true}
