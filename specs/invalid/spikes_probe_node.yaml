# expect: NS209 line 7
nspec: 1
name: probe
nodes:
  n: {dimensions: 1}
probes:
  p: {of: n, kind: spikes}
