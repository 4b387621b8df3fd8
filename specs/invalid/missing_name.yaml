# expect: NS111 line 2
nspec: 1
ensembles:
  a: {n_neurons: 10, dimensions: 1}
