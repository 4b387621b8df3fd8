# expect: NS101 line 3
nspec: 1
name: café
