# expect: NS211 line 8
nspec: 1
name: reversed
ensembles:
  a:
    n_neurons: 10
    dimensions: 1
    max_rates: {uniform: [300, 200]}
