# expect: NS114 line 5
nspec: 1
name: huge
ensembles:
  a: {n_neurons: 1000000000000, dimensions: 1}
