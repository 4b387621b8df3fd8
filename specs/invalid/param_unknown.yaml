# expect: NS216 line 6
nspec: 1
name: params
params: {n: 100}
ensembles:
  a: {n_neurons: "2 * m", dimensions: 1}
