# expect: NS219 line 8
nspec: 1
name: function_nan
ensembles:
  a: {n_neurons: 50, dimensions: 1}
  b: {n_neurons: 50, dimensions: 1}
connections:
  - {from: a, to: b, function: "sqrt(x)"}
