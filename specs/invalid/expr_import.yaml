# expect: NS231 line 5
nspec: 1
name: evil
inputs:
  u: {function: "__import__('os').system('echo pwned')"}
