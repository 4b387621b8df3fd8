# expect: NS117 line 5
nspec: 1
name: badname
ensembles:
  2fast: {n_neurons: 10, dimensions: 1}
