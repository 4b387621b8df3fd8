# expect: NS115 line 2
nspec: 2
name: future
