# expect: NS210 line 8
nspec: 1
name: file
ensembles:
  a:
    n_neurons: 10
    dimensions: 1
    encoders: {file: no_such_file.npy}
