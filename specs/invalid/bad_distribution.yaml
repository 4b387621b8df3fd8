# expect: NS211 line 8
nspec: 1
name: dist
ensembles:
  a:
    n_neurons: 10
    dimensions: 1
    max_rates: {gaussian: [200, 10]}
