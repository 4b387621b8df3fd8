# expect: NS205 line 9
nspec: 1
name: loop
nodes:
  p: {dimensions: 1}
  q: {dimensions: 1}
connections:
  - {from: p, to: q, synapse: null}
  - {from: q, to: p, synapse: null}
