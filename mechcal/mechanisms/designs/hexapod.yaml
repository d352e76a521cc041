# Gough-Stewart hexapod: nominal design of mechcal's built-in `hexapod`.
# A plausible 6-6 machine, not a particular product.  Units: lengths mm,
# angles rad.
#
# Frames.  Base frame: origin at the centre of the base joint plane, z up.
# Platform frame: origin at the centre of the platform joint plane, z along
# the platform normal; at the home pose it is the base frame lifted 700 mm.
# The measured pose (x, y, z, phi_x, phi_y, phi_z) is the platform frame in
# the base frame, R = Rz(phi_z) Ry(phi_y) Rx(phi_x) (see hexapod.py).
#
# Layout.  Base joints on a circle of radius 500 mm in three pairs centred at
# 0, 120 and 240 deg, 30 deg apart within a pair (-15, 15, 105, 135, 225,
# 255 deg); platform joints on a circle of radius 250 mm in three pairs
# centred at 60, 180 and 300 deg, also 30 deg apart (45, 75, 165, 195, 285,
# 315 deg).  Leg i joins base joint i to the platform joint 30 deg away from
# it (-15 -> -45, 15 -> 45, 105 -> 75, 135 -> 165, 225 -> 195, 255 -> 285):
# the usual zig-zag of a Stewart platform.  At home every leg is 765.5 mm
# long between joint centres; with l0 = 600 mm the leg readings s are the
# extensions beyond 600 mm, about 20 ... 325 mm over the workspace below.
units: {length: mm, angle: rad}
nominal:
  # base joint centres, base frame
  b1_x: 482.9629
  b1_y: -129.4095
  b1_z: 0.0
  b2_x: 482.9629
  b2_y: 129.4095
  b2_z: 0.0
  b3_x: -129.4095
  b3_y: 482.9629
  b3_z: 0.0
  b4_x: -353.5534
  b4_y: 353.5534
  b4_z: 0.0
  b5_x: -353.5534
  b5_y: -353.5534
  b5_z: 0.0
  b6_x: -129.4095
  b6_y: -482.9629
  b6_z: 0.0
  # platform joint centres, platform frame
  a1_x: 176.7767
  a1_y: -176.7767
  a1_z: 0.0
  a2_x: 176.7767
  a2_y: 176.7767
  a2_z: 0.0
  a3_x: 64.7048
  a3_y: 241.4815
  a3_z: 0.0
  a4_x: -241.4815
  a4_y: 64.7048
  a4_z: 0.0
  a5_x: -241.4815
  a5_y: -64.7048
  a5_z: 0.0
  a6_x: 64.7048
  a6_y: -241.4815
  a6_z: 0.0
  # leg offsets: joint-to-joint length at reading s = 0
  l0_1: 600.0
  l0_2: 600.0
  l0_3: 600.0
  l0_4: 600.0
  l0_5: 600.0
  l0_6: 600.0
inputs: [s1, s2, s3, s4, s5, s6]            # leg length readings (extension beyond l0)
outputs: [x, y, z, phi_x, phi_y, phi_z]     # platform pose, measured externally

legs: 6          # 7: add the measuring leg below (redundant sensor, self-calibration)

# The optional seventh leg (used with legs: 7): a passive measuring leg from
# the base circle at 60 deg (between two base pairs) to the platform circle
# at 0 deg (between two platform pairs); 823 mm at home, s7 about 28 ... 328 mm
# over the workspace.
leg7:
  b7_x: 250.0
  b7_y: 433.0127
  b7_z: 0.0
  a7_x: 250.0
  a7_y: 0.0
  a7_z: 0.0
  l0_7: 650.0

# Home pose: the start of the forward kinematics' Newton iterations
# (a local solution: the one nearest home).
home: {x: 0.0, y: 0.0, z: 700.0, phi_x: 0.0, phi_y: 0.0, phi_z: 0.0}

# Workspace for simulation (Hexapod.random_poses): uniform in these ranges;
# `phi` is the range of each of phi_x, phi_y, phi_z (give phi_x ... to differ).
workspace:
  x: [-100.0, 100.0]
  y: [-100.0, 100.0]
  z: [620.0, 780.0]
  phi: [-0.1, 0.1]

# Manufacturing errors to simulate a real machine: |error| uniform in the
# range, random sign (joint centres and leg offsets alike).
manufacturing_errors:
  length_mm: [0.05, 0.5]
# Instruments: a 6-D tracker about 2 um (position) and 5 urad (orientation),
# leg encoders about 1 um (1 sigma).
