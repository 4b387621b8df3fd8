# expect: NS116 line 8
nspec: 1
name: ref
ensembles:
  a: {n_neurons: 10, dimensions: 2}
  b: {n_neurons: 10, dimensions: 1}
connections:
  - {from: "a[1:", to: b}
