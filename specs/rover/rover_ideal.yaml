# The reference: the rover driven by the ideal control law from ground truth
# (nspec/robots/rover.py), no network: the turning_circle law, which steers away
# from a target inside the full-lock turning circle instead of orbiting it
# (README.md; the paper's law is rover_ideal_paper.yaml). rover_nef and rover_full
# are measured against it on the same seed and target sequence.
nspec: 1
name: rover_ideal
dt: 0.001
seed: 0
robot:
  mjcf: rover.xml
  substeps: 2
  task: {type: rover_target, reach_distance: 0.2, min_distance: 1.0, max_distance: 2.5, law: turning_circle}
  controller: {type: ideal_rover, k_a: 1.0, k_p: 10.0, law: turning_circle}
  sensors:
    cams: {cameras: [front, left, back, right], size: [32, 32]}
