# The adaptive arm on the loihi target (emulator): as arm_adapt.yaml, on
# specs/arm/arm_adaptive_host_projection.yaml, whose host projects (q, dq) onto
# the 13-D sphere with the same means/scales (loihi cannot project on chip:
# NS401). Only the adaptive controller: PD and PID run no network, their rows
# are in arm_adapt's results.
nspec_experiment: 1
name: arm_adapt_loihi
spec: ../arm/arm_adaptive_host_projection.yaml
duration: 75.0
seeds: {count: 5}
targets: [loihi]
task:
  type: arm_reach
  error: ctrl_error
  output: u_adapt
  host_projection:
    input: state
    means: [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    scales: [3.141592653589793, 2.2, 2.7, 3.141592653589793, 2.5, 3.141592653589793, 3, 3, 3, 3, 3, 3]
cases:
  - {robot.controller.type: osc_pd, robot.task.adapt: true}
metrics:
  norm_first: {task: norm_first}
  norm_b1: {task: norm_b1}
  norm_b2: {task: norm_b2}
  norm_b3: {task: norm_b3}
  norm_b4: {task: norm_b4}
  norm_b5: {task: norm_b5}
  norm_last: {task: norm_last}
  ctrl_us_median: {task: ctrl_us_median}
  ctrl_us_p99: {task: ctrl_us_p99}
  net_us_median: {task: net_us_median}
  net_us_p99: {task: net_us_p99}
  net_share: {task: net_share}
