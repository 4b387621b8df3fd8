# Loihi 1 hardware profile (numbers from REFERENCE.md section 2).
# A spec selects a profile under `targets: loihi: profile:` by name (a file in
# this folder) or by a path relative to the spec; a user file has these keys.
name: tiny
description: a tiny test chip (2 cores of 512 compartments)
chip:
  cores: 2
board:
  max_chips: 1
core:
  compartments: 512
  input_axons: 4096
  output_axons: 4096
  synapse_words: 16384       # words of synapse memory
  word_bits: 64
  compartment_configs: 32
  threshold_configs: 16
  synapse_configs: 16
  trace_configs: 3
synapse_cost:                # a chunk of <= chunk_weights weights costs n*weight_bits + header_bits,
  chunk_weights: 64          # rounded up to whole words; a sparse chunk adds index bits per weight
  weight_bits: 8
  header_bits: 10
formats:
  decay_bits: 12             # u, v decay as x * (4096 - d) / 4096
  weight_mantissa: 127       # 8-bit signed mantissa after the shared 2x step
  weight_exp: [-6, 7]        # the accumulator gets w * 2^(7 + exp)
  vth_mantissa_bits: 17
  vth_exp: 6
  bias_mantissa_bits: 13     # signed
  bias_exp_max: 7
  accumulator_bits: 21       # input accumulator wraps into [-2^21, 2^21)
  state_bits: 23             # u, u + bias and v wrap into [-2^23, 2^23)
  refractory_max: 63
learning:
  trace_every: 2             # pre traces updated every 2 steps
  weight_every: 4            # weights every 4 steps (a learning epoch)
  error_scale: 100           # errors x100, rounded, clipped to +-error_clip
  error_clip: 127
  trace_max: 127             # 7-bit traces
io:
  input_rate: 500            # on/off host inputs fire at input_rate * (1 +- x) Hz (at dt = 1 ms)
  decode_pairs: 10           # on/off decode-neuron pairs a dimension
