# expect: NS221 line 8
nspec: 1
name: tiny_tau_rc
ensembles:
  a:
    n_neurons: 50
    dimensions: 1
    neuron: {type: lif, tau_rc: 1e-300}
