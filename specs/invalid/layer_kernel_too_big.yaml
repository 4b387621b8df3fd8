# expect: NS212 line 10
nspec: 1
name: layers
inputs:
  img: {host: [4, 4, 1]}
layers:
  net:
    input: img
    stack:
      - {type: conv2d, filters: 4, kernel: 5}
      - {type: flatten}
