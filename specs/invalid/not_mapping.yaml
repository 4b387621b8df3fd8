# expect: NS108 line 2
- nspec: 1
- name: list
