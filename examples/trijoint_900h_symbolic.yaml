# Trijoint 900H written as a YAML mechanism: the same model as the built-in
# plugin trijoint_900h (docs/mechanisms.md), in
# assembly mode +1, with the nominal design of
# mechcal/mechanisms/designs/trijoint_900h.yaml.
#
#   mechcal.mechanisms.yaml_mechanism.load_symbolic_mechanism("examples/trijoint_900h_symbolic.yaml")
#
# The expressions are parsed, checked against a whitelist and turned into
# sympy expressions; mechcal derives the Jacobians and generates the numpy
# code as for the built-in plugin (and caches it).
name: trijoint_yaml
description: Trijoint 900H planar hybrid machining centre, written in YAML; mm, rad
units: {length: mm, angle: rad}

parameters:
  x1P2:  {value: -2100.0, kind: length, description: start of guide 2 (s12 = 0)}
  y1P2:  {value: 1100.0,  kind: length}
  x1P5:  {value: -1900.0, kind: length, description: start of guide 5 (s15 = 0)}
  y1P5:  {value: 50.0,    kind: length}
  beta2: {value: -0.15,   kind: angle,  description: direction of guide 2}
  beta5: {value: 0.0,     kind: angle,  description: direction of guide 5}
  l3:    {value: 1200.0,  kind: length, description: arm 3 from O23 to A}
  l4:    {value: 700.0,   kind: length, description: arm 4 from O54 to A}
  x4V:   {value: -500.0,  kind: length, description: spindle centre V in arm 4's frame}
  y4V:   {value: 50.0,    kind: length}

inputs: {s12: length, s15: length}     # carriage positions along guides 2 and 5
outputs: {xV: length, yV: length}      # spindle centre V

intermediates:                         # in order; each may use the ones before it
  O23x: x1P2 + s12*cos(beta2)
  O23y: y1P2 + s12*sin(beta2)
  O54x: x1P5 + s15*cos(beta5)
  O54y: y1P5 + s15*sin(beta5)
  Dx: O23x - O54x
  Dy: O23y - O54y
  r: sqrt(Dx**2 + Dy**2)
  cos_gamma: (l4**2 + r**2 - l3**2)/(2*l4*r)
  gamma: acos(cos_gamma)               # assembly mode +1
  delta: atan2(cos(beta5)*Dy - sin(beta5)*Dx, cos(beta5)*Dx + sin(beta5)*Dy)
  theta: beta5 + delta - gamma
  a: l4 - x4V
  xV_model: O54x + a*cos(theta) + y4V*sin(theta)
  yV_model: O54y + a*sin(theta) - y4V*cos(theta)

constraints:                           # measured minus computed (mm)
  xV: xV - xV_model
  yV: yV - yV_model

forward:                               # closed-form forward kinematics
  xV: xV_model
  yV: yV_model

domain:                                # poses outside are reported by row
  - {expr: cos_gamma, low: -1, high: 1}
  - {expr: r, low: 1.0e-9}

initial_inputs: {s12: 900.0, s15: 750.0}   # Newton's start for the inverse kinematics

# For mechcal.simulate: the 11 x 9 = 99-pin plate and the manufacturing errors.
pin_plate: {nx: 11, ny: 9, x: [-550.0, 550.0], y: [-450.0, 450.0]}
manufacturing_errors:
  length_mm: [0.2, 1.0]
  angle_rad: [0.0002, 0.0005]
