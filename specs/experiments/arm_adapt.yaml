# The adaptive arm (issue 7; specs/arm/README.md): 50 reaches to one target with
# a 0.9 kg payload the controller does not model, continuous learning, 5 seeds
# (the seed sets every ensemble parameter: encoders, intercepts, rates, voltages).
#
# Controllers (cases): PD = osc_pd, PID = osc_pid, adaptive = osc_pd + the
# 1000-neuron PES ensemble stepped from the control loop (robot.task.adapt).
# PD and PID run no network, so their rows repeat across targets and seeds.
# Error of a reach: integrated distance of the hand from the ideal straight-line
# minimum-jerk path, sum ||x - x*(t)|| dt over the 1.5 s reach (m s). Normalised:
# 0% = PD without the payload, 100% = PD with it (computed by the task).
# norm_b1..b5: mean over reaches 1-10, ..., 41-50. Latency per control step
# (controller + network, physics excluded) and the network's own share.
#
# loihi has no input_projection: specs/experiments/arm_adapt_loihi.yaml runs the
# same protocol on a spec whose host does the projection.
nspec_experiment: 1
name: arm_adapt
spec: ../arm/arm_adaptive.yaml
duration: 75.0          # informational: the task runs robot.task.reaches x reach_time
seeds: {count: 5}
targets: [cpu, torch]
task: {type: arm_reach, q: q, dq: dq, error: ctrl_error, output: u_adapt}
cases:
  - {robot.controller.type: osc_pd, robot.task.adapt: false}
  - {robot.controller.type: osc_pid, robot.task.adapt: false}
  - {robot.controller.type: osc_pd, robot.task.adapt: true}
metrics: &metrics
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
