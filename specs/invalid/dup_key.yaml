# expect: NS103 line 6
nspec: 1
name: dup
ensembles:
  a: {n_neurons: 10, dimensions: 1}
  a: {n_neurons: 20, dimensions: 1}
