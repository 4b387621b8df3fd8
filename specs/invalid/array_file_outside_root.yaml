# expect: NS125 line 8
nspec: 1
name: outside
ensembles:
  a:
    n_neurons: 10
    dimensions: 1
    encoders: {file: /etc/passwd}
