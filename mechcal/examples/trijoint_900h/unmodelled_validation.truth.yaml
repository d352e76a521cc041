mechanism: trijoint_900h
mechcal_version: 0.1.0
units:
  length: mm
  angle: rad
machine_seed: 11
noise_seed: 3
noise:
  outputs: 0.002
  inputs: 0.0
d_true:
  x1P2: -2099.6971438377846
  y1P2: 1099.3188013139013
  x1P5: -1900.2229512066976
  y1P5: 49.057431181631706
  beta2: -0.14977887382715374
  beta5: -0.00048449853598753255
  l3: 1200.6975068742372
  l4: 699.3908879825574
  x4V: -499.26972563798654
  y4V: 49.689625541706434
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
n_poses: 357
unmodelled:
  units: mm
  guide_bow: 0.008
  guide_wave: 0.0015
  guide_wave_pitch: 200.0
  drive_error: 0.001
  drive_pitch: 25.0
  joint_play: 0.0
  bow_travel:
    s12:
    - 146.61763964975307
    - 1671.5691589438095
    s15:
    - 150.0
    - 1357.9835166079222
  bow_sign:
    s12: -1.0
    s15: 1.0
  wave_phase:
    s12: 2.489122087504974
    s15: 3.725061354017936
  drive_phase:
    s12: 1.7680209828400328
    s15: 6.228417364235458
  machine_stream: numpy default_rng([machine_seed, 2])
  joint_play_stream: null
targets:
  kind: grid
  nx: 21
  ny: 17
  x:
  - -540.0
  - 540.0
  y:
  - -440.0
  - 440.0
data_file: unmodelled_validation.csv
design: built-in
