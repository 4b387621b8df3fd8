# expect: NS208 line 8
nspec: 1
name: icpt
ensembles:
  a:
    n_neurons: 10
    dimensions: 1
    intercepts: {uniform: [-1.5, 0.9]}
