mechanism: trijoint_900h
mechcal_version: 0.1.0
units:
  length: mm
  angle: rad
machine_seed: 7
noise_seed: 1
noise:
  outputs: 0.002
  inputs: 0.0
d_true:
  x1P2: -2099.2999236267165
  y1P2: 1100.8205485521962
  x1P5: -1900.3801657519925
  y1P5: 49.10115724368299
  beta2: -0.15020157959136968
  beta5: 0.0004391208286256139
  l3: 1200.574347962275
  l4: 699.5772595103194
  x4V: -499.5961043298767
  y4V: 49.39636139283364
d_nominal:
  x1P2: -2100.0
  y1P2: 1100.0
  x1P5: -1900.0
  y1P5: 50.0
  beta2: -0.15
  beta5: 0.0
  l3: 1200.0
  l4: 700.0
  x4V: -500.0
  y4V: 50.0
n_poses: 99
targets:
  kind: pin_plate
  nx: 11
  ny: 9
  x:
  - -550.0
  - 550.0
  y:
  - -450.0
  - 450.0
data_file: calibration.csv
design: built-in
