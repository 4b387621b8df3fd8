# expect: NS117 line 8
# a probe's name becomes a file name (<name>.png under run -o): it must be a name, not a path
nspec: 1
name: probe_path
ensembles:
  a: {n_neurons: 10, dimensions: 1}
probes:
  "../../x": {of: a}
