# expect: NS110 line 4
nspec: 1
name: typo
ensemble:
  a: {n_neurons: 10, dimensions: 1}
