# expect: NS206 line 11
nspec: 1
name: pes
ensembles:
  pre: {n_neurons: 10, dimensions: 2}
  post: {n_neurons: 10, dimensions: 2}
  err: {n_neurons: 10, dimensions: 1}
connections:
  - from: pre
    to: post
    learning: {error: err}
