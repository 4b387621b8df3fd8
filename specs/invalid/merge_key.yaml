# expect: NS109 line 7
nspec: 1
name: merge
defaults: &d {n_neurons: 10, dimensions: 1}
ensembles:
  a:
    <<: *d
