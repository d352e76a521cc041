# A UR10-like 6R arm in modified Denavit-Hartenberg parameters (Craig):
#   A_i(q_i) = Rx(alpha_i) Tx(a_i) Rz(theta_i + q_i) Tz(d_i)
#   p = T_base A_1(q_1) ... A_6(q_6) [tool; 1],  T_base = Trans(x, y, z) Rz(rz) Ry(ry) Rx(rx)
# Nominal values as in the UR10-like benchmark (serial_ur10_mdh.json):
# shoulder height 118 mm, upper arm 612.7 mm, forearm 571.6 mm, joints 2, 3, 4
# parallel, wrist offsets 163.9 / 115.7 / 92.2 mm, a tool point 40, -20, 110 mm
# in the flange frame; the base frame coincides with the measuring frame.
# Units: lengths mm, angles rad.
units: {length: mm, angle: rad}
joints: [R, R, R, R, R, R]
measure: position        # tool position (x, y, z); 'pose' adds its rotation vector (rx, ry, rz)
nominal:
  alpha1: 0.0
  a1: 0.0
  theta1: 0.0
  d1: 118.0
  alpha2: 1.5707963267948966
  a2: 0.0
  theta2: 3.141592653589793
  d2: 0.0
  alpha3: 0.0
  a3: 612.7
  theta3: 0.0
  d3: 0.0
  alpha4: 0.0
  a4: 571.6
  theta4: 0.0
  d4: 163.9
  alpha5: -1.5707963267948966
  a5: 0.0
  theta5: 0.0
  d5: 115.7
  alpha6: 1.5707963267948966
  a6: 0.0
  theta6: 3.141592653589793
  d6: 92.2
  base_x: 0.0
  base_y: 0.0
  base_z: 0.0
  base_rz: 0.0
  base_ry: 0.0
  base_rx: 0.0
  tool_x: 40.0
  tool_y: -20.0
  tool_z: 110.0
inputs: [q1, q2, q3, q4, q5, q6]   # joint angles, rad
outputs: [x, y, z]                 # tool point in the measuring frame, mm

# Manufacturing errors to simulate a real arm: |error| uniform in the range,
# random sign (the benchmark's truth: U(-1, 1) mm on lengths, U(-0.1, 0.1) deg on angles).
manufacturing_errors:
  length_mm: [0.0, 1.0]
  angle_rad: [0.0, 0.0017453292519943296]
