# expect: NS203 line 9
nspec: 1
name: index
ensembles:
  a: {n_neurons: 10, dimensions: 2}
  b: {n_neurons: 10, dimensions: 1}
connections:
  - {from: a, to: "b[0]", function: "x[0]"}
  - {from: "a[0]", to: "b[3]"}
