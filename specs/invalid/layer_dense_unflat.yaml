# expect: NS212 line 11
nspec: 1
name: layers
inputs:
  img: {host: [8, 8, 3]}
layers:
  net:
    input: img
    stack:
      - {type: conv2d, filters: 4, kernel: 3}
      - {type: dense, units: 2}
