# expect: NS257 line 7
nspec: 1
name: syn
ensembles:
  a: {n_neurons: 10, dimensions: 1}
probes:
  a: {of: a, synapse: {alpha: 0.01}}
