# Decoded functions: a square, a product and an angle, with params in numeric fields.
nspec: 1
name: functions
dt: 0.001
seed: 3
params: {n: 400, gain: 0.5, freq: 0.5}
inputs:
  xy:
    function: "[0.8 * sin(2 * pi * freq * t), 0.8 * cos(2 * pi * 0.3 * t)]"
ensembles:
  pair:
    n_neurons: "2 * n"
    dimensions: 2
    radius: 1.2                  # the input reaches 0.8 on each axis
  square: {n_neurons: n, dimensions: 1, radius: 0.7}
  product: {n_neurons: n, dimensions: 1, radius: 0.7}
  angle: {n_neurons: n, dimensions: 1, radius: "gain * pi"}
connections:
  - {from: xy, to: pair}
  - {from: "pair[0]", to: square, function: "x ** 2"}
  - {from: pair, to: product, function: "x[0] * x[1]"}
  # arctan2 jumps from pi to -pi on the negative x axis, which no smooth decoder follows
  - {from: pair, to: angle, function: "arctan2(x[1], x[0])", transform: gain}  # nspec: ignore[W101]
probes:
  square: {of: square, synapse: 0.02}
  product: {of: product, synapse: 0.02}
  angle: {of: angle, synapse: 0.02}
