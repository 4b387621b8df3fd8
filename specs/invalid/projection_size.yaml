# expect: NS215 line 9
nspec: 1
name: proj
ensembles:
  a:
    n_neurons: 10
    dimensions: 3
    input_projection:
      means: [0, 0]
