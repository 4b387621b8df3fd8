# expect: NS232 line 9
nspec: 1
name: fn
params: {k_p: 1.0}
ensembles:
  a: {n_neurons: 10, dimensions: 1}
  b: {n_neurons: 10, dimensions: 1}
connections:
  - {from: a, to: b, function: "k_q * x"}
