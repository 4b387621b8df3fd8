# expect: NS110 line 5
nspec: 1
name: typo
ensembles:
  a: {n_neuron: 10, dimensions: 1}
