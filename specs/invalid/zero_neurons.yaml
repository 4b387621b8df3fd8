# expect: NS114 line 5
nspec: 1
name: zero
ensembles:
  a: {n_neurons: 0, dimensions: 1}
