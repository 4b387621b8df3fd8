# expect: NS102 line 6
nspec: 1
name: broken
ensembles:
  a: {n_neurons: 10, dimensions: 1
  b: {n_neurons: 10, dimensions: 1}
