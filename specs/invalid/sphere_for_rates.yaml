# expect: NS211 line 8
nspec: 1
name: sphere
ensembles:
  a:
    n_neurons: 10
    dimensions: 1
    intercepts: {sphere: scattered}
