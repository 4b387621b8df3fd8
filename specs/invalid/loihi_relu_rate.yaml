# expect: NS207 line 10
nspec: 1
name: loihi
dt: 0.001
ensembles:
  a:
    n_neurons: 10
    dimensions: 1
    neuron: loihi_spiking_relu
    max_rates: {uniform: [500, 1200]}
