# expect: NS204 line 8
nspec: 1
name: fsize
ensembles:
  a: {n_neurons: 10, dimensions: 2}
  b: {n_neurons: 10, dimensions: 1}
connections:
  - {from: a, to: b, function: "[x[0], x[1]]"}
