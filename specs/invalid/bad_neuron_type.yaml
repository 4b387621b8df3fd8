# expect: NS113 line 8
nspec: 1
name: neuron
ensembles:
  a:
    n_neurons: 10
    dimensions: 1
    neuron: {type: izhikevich}
