# expect: NS212 line 10
nspec: 1
name: layers
inputs:
  img: {host: [4, 4, 1]}
layers:
  net:
    input: img
    stack:
      - {type: conv1d, filters: 4, kernel: 3}
      - {type: flatten}
