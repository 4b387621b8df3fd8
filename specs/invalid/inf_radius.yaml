# expect: NS218 line 5
nspec: 1
name: inf_radius
ensembles:
  a: {n_neurons: 50, dimensions: 1, radius: .inf}
