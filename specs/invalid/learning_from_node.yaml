# expect: NS213 line 9
nspec: 1
name: pesnode
nodes:
  n: {dimensions: 1}
ensembles:
  post: {n_neurons: 10, dimensions: 1}
connections:
  - {from: n, to: post, learning: {error: post}}
