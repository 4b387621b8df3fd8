# expect: NS233 line 5
nspec: 1
name: fn
inputs:
  u: {function: "sine(t)"}
