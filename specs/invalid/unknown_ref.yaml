# expect: NS201 line 8
nspec: 1
name: ref
ensembles:
  steer: {n_neurons: 10, dimensions: 1}
  accel: {n_neurons: 10, dimensions: 1}
connections:
  - {from: stear, to: accel}
