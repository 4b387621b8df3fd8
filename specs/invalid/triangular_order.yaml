# expect: NS211 line 8
nspec: 1
name: tri
ensembles:
  a:
    n_neurons: 10
    dimensions: 1
    intercepts: {triangular: [0.5, 0.1, 0.9]}
