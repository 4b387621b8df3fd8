# expect: NS112 line 6
nspec: 1
name: types
ensembles:
  a:
    n_neurons: [10]
    dimensions: 1
