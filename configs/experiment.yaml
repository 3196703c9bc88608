# Paper Sec. V experiment, simulated: 6 DoF, 100 + 20·sin(t) ms each way, five 10 s moves.
# 1 kHz, ξ = 6.8 Ns/m, the operator moves along X, Y, Z, then rotates about X and Y, 10 s each,
# while a second operator at the follower resists. Axes 3..5 are rotations (rad, N·m)
# modelled like the translations. Used by `teleop experiment` (override with --set).
dof: 6
duration: 50.0
leader:
  xi: 6.8
  force: {kind: axes, amplitude: 40.0, segment: 10.0, frequency: 0.5, order: [0, 1, 2, 3, 4]}
follower:
  environment: {kind: operator, stiffness: 60.0, damping: 15.0, yield_tau: 2.0}
channel:
  l2f: {delay: {kind: sine, base: 0.1, amplitude: 0.02, frequency: 0.15915494309189535}}
  f2l: {delay: {kind: sine, base: 0.1, amplitude: 0.02, frequency: 0.15915494309189535}}
