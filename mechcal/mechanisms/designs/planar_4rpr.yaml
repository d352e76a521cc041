# Planar 4-RPR parallel robot: nominal design of mechcal's built-in
# `planar_4rpr`.  A plausible redundantly actuated machine, not a particular
# product.  Units: lengths mm, angles rad.
#
# Frames.  Base frame: origin at the centre of the base square, x and y along
# its sides.  Platform frame: origin midway between the trapezoid's parallel
# sides, x across them; at the home pose it coincides with the base frame.
# The pose (x, y, theta) is the platform frame in the base frame, theta
# counter-clockwise.
#
# Layout.  Base joints at the corners of a 1000 mm square; platform joints
# on a trapezoid 300 mm wide, its sides 200 mm (x = +150) and 320 mm
# (x = -150) long.  Leg i runs from base corner i to the platform corner a
# quarter turn further round (b1 bottom left -> a1, b2 bottom right -> a2,
# ...), so that every leg has a lever arm about the platform centre and the
# legs hold the rotation as well as the translation.
#
# Why a trapezoid: platform joints that are a similar copy of the base
# joints, leg by leg (a_i = k R b_i + t, as with a 300 mm square turned a
# quarter turn), leave exact null directions in self-calibration besides the
# six gauge motions (with the squares three: rank 11 of 20 instead of 14;
# two for a general quadrilateral and its copy).  Any other shape removes
# them; of the shapes tried (rectangles, kites, trapezoids, random
# quadrilaterals near the squares) this trapezoid gave about the largest
# smallest singular value (docs/mechanisms.md).
#
# At home the legs are 763.2, 694.6, 733.6 and 747.1 mm long; with l0 =
# 420 mm the readings s are the extensions beyond 420 mm, about 4 ... 604 mm
# over the workspace below.
units: {length: mm, angle: rad}
nominal:
  # base joints, base frame
  b1_x: -500.0
  b1_y: -500.0
  b2_x: 500.0
  b2_y: -500.0
  b3_x: 500.0
  b3_y: 500.0
  b4_x: -500.0
  b4_y: 500.0
  # platform joints, platform frame
  a1_x: 150.0
  a1_y: -100.0
  a2_x: 150.0
  a2_y: 100.0
  a3_x: -150.0
  a3_y: 160.0
  a4_x: -150.0
  a4_y: -160.0
  # leg offsets: joint-to-joint length at reading s = 0
  l0_1: 420.0
  l0_2: 420.0
  l0_3: 420.0
  l0_4: 420.0
inputs: [s1, s2, s3, s4]        # leg readings (extension beyond l0)
outputs: [x, y, theta]          # platform pose (measured externally, or unmeasured: self-calibration)

# Home pose: the start of the forward kinematics' Newton iterations (legs 1-3).
home: {x: 0.0, y: 0.0, theta: 0.0}

# Workspace for simulation (Planar4RPR.random_poses): uniform in these ranges
# (a wide rotation range: self-calibration needs it, see docs/mechanisms.md).
# Over it df/dv (moments over 300 mm) has a condition number below 1.6 (3.8
# for legs 1-3 alone, the forward kinematics).
workspace:
  x: [-150.0, 150.0]
  y: [-150.0, 150.0]
  theta: [-0.4, 0.4]

# Manufacturing errors to simulate a real machine: |error| uniform in the
# range, random sign (joint positions and leg offsets alike).
manufacturing_errors:
  length_mm: [0.05, 0.5]
# Instruments: leg encoders about 1 um (1 sigma).
