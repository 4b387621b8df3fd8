# expect: NS231 line 8
nspec: 1
name: evil
ensembles:
  a: {n_neurons: 10, dimensions: 1}
  b: {n_neurons: 10, dimensions: 1}
connections:
  - {from: a, to: b, function: "x.__class__"}
