# expect: NS231 line 8
nspec: 1
name: evil
ensembles:
  a: {n_neurons: 10, dimensions: 2}
  b: {n_neurons: 10, dimensions: 2}
connections:
  - {from: a, to: b, function: "[v * 2 for v in x]"}
