# expect: NS207 line 8
nspec: 1
name: rates
ensembles:
  a:
    n_neurons: 10
    dimensions: 1
    max_rates: {uniform: [200, 600]}
