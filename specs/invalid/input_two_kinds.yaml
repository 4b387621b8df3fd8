# expect: NS117 line 5
nspec: 1
name: inputs
inputs:
  u: {value: 1, function: "t"}
