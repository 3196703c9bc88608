# The MuJoCo arm teleoperated in six axes: the operator moves the handle along x, y, z and turns
# it about x, y, z in turn (4 N and 4 N·m sines, 2 s per axis), 100 ms ± 5 ms each way. The wall
# 3 cm ahead is touched during the x segment. Run it: teleop demo --config arm-6dof.
# drift_tau 30 ms: the arm's own velocity loop lags ~20 ms, and a 10 ms drift loop around it
# limit-cycles about x (±57 mrad at 2.5 Hz measured; docs/arm.md).
duration: 12.0
dof: 6
stabilizer: {name: tbps2, options: {v_max: 1.0, drift_tau: 0.03}}
leader:
  period: 0.001
  xi: 5.0
  operator: {mass: 0.3, damping: 15.0, stiffness: 80.0}
  force: {kind: axes, amplitude: 4.0, segment: 2.0, frequency: 0.5, order: [0, 1, 2, 3, 4, 5]}
follower:
  period: 0.001
  device: {kind: mujoco}
  arm:
    wall: {position: 0.03, stiffness: 5000.0, damping: 20.0}
    block: {position: 0.08, stiffness: 300.0, damping: 5.0}
channel:
  l2f: {delay: {kind: constant, base: 0.1, jitter: {dist: normal, scale: 0.005, corr: 0.9}}}
  f2l: {delay: {kind: constant, base: 0.1, jitter: {dist: normal, scale: 0.005, corr: 0.9}}}
