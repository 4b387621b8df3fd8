# expect: NS109 line 4
nspec: 1
name: timestamp_seed
seed: 2001-12-14
