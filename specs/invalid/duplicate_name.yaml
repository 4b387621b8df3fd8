# expect: NS202 line 7
nspec: 1
name: dupname
inputs:
  a: {value: 1}
ensembles:
  a: {n_neurons: 10, dimensions: 1}
