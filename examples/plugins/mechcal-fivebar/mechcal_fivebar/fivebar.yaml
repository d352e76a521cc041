# Five-bar: nominal design of the mechcal-fivebar plugin's planar five-bar.
# Units: lengths mm, angles rad.  Frame: origin midway between the base joints,
# x to the right, y up (towards the workspace).
#
# Base joints A1 (left) and A2 (right), 200 mm apart; proximal links r1, r2
# (200 mm) turn about them by the actuated angles s1, s2 plus the encoder
# offsets th1, th2; distal links l1, l2 (300 mm) meet at the tool point V.
# th = pi/2: an encoder reads 0 with its proximal link pointing up (+y), and
# positive angles turn it counter-clockwise.  Over the workspace below, s1 stays
# in [0.10, 1.62] rad (elbow 1 out to the left) and s2 in [-1.62, -0.10] rad.
units: {length: mm, angle: rad}
parameters: [xA1, yA1, xA2, yA2, r1, r2, l1, l2, th1, th2]
nominal:
  xA1: -100.0     # base joint 1
  yA1: 0.0
  xA2: 100.0      # base joint 2
  yA2: 0.0
  r1: 200.0       # proximal link 1, A1 -> B1
  r2: 200.0       # proximal link 2, A2 -> B2
  l1: 300.0       # distal link 1, B1 -> V
  l2: 300.0       # distal link 2, B2 -> V
  th1: 1.5707963267948966   # encoder offsets (pi/2)
  th2: 1.5707963267948966
inputs: [s1, s2]        # actuated angles
outputs: [x, y]         # tool point V

# Workspace and calibration plate: 7 x 6 = 42 pins, numbered row by row
# (pose = iy * nx + ix).  Over it the distal links meet at 81..130 degrees
# (parallel singularity at 0 and 180) and each distal link turns 58..130 degrees
# from the direction of its proximal link (serial singularities at 0 and 180).
pin_plate:
  nx: 7           # 40 mm pitch
  ny: 6           # 30 mm pitch
  x: [-120.0, 120.0]
  y: [230.0, 380.0]

# Manufacturing errors to simulate a real machine: |error| uniform in the
# range, random sign.  The encoder offsets are the large angular errors.
manufacturing_errors:
  length_mm: [0.05, 0.3]
  angle_rad: [0.0005, 0.002]
# Instruments: the tool point probed on the plate, about 2 um (1 sigma) per axis.
