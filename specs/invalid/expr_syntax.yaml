# expect: NS230 line 5
nspec: 1
name: fn
inputs:
  u: {function: "sin(t"}
