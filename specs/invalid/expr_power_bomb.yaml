# expect: NS234 line 5
nspec: 1
name: evil
inputs:
  u: {function: "9**9**9"}
