# expect: NS113 line 10
nspec: 1
name: layers
inputs:
  img: {host: [4, 4, 1]}
layers:
  net:
    input: img
    stack:
      - {type: lstm, units: 4}
