# expect: NS203 line 8
nspec: 1
name: slice
ensembles:
  steer: {n_neurons: 10, dimensions: 3}
  b: {n_neurons: 10, dimensions: 2}
connections:
  - {from: "steer[2:5]", to: b}
