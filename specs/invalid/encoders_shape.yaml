# expect: NS204 line 8
nspec: 1
name: enc
ensembles:
  a:
    n_neurons: 2
    dimensions: 2
    encoders: [[1, 0], [0, 1], [1, 1]]
