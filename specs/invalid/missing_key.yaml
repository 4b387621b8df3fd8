# expect: NS111 line 5
nspec: 1
name: missing
ensembles:
  a: {n_neurons: 10}
