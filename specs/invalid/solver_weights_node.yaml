# expect: NS214 line 9
nspec: 1
name: solver
nodes:
  n: {dimensions: 1}
ensembles:
  a: {n_neurons: 10, dimensions: 1}
connections:
  - {from: a, to: n, solver: {weights: true}}
