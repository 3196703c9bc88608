# A MuJoCo arm pressing on a stiff wall under 200 ms each way with jitter (the follower in contact).
# The operator reaches 3 cm to the wall, presses with up to 4 N for 3 s and withdraws, every 6 s;
# the wall is a 5 kN/m plate. Run it: teleop demo --config arm-wall (or teleop sim --config arm-wall).
duration: 30.0
stabilizer: {name: tbps2, options: {v_max: 1.0}}
leader:
  period: 0.001
  xi: 5.0
  operator: {mass: 0.3, damping: 15.0, stiffness: 80.0}
  force: {kind: presses, amplitude: 4.0, start: 0.5, width: 3.0, segment: 6.0}
follower:
  period: 0.001
  device: {kind: mujoco}
  arm:
    wall: {position: 0.03, stiffness: 5000.0, damping: 20.0}
    block: {position: 0.08, stiffness: 300.0, damping: 5.0}
channel:
  l2f: {delay: {kind: constant, base: 0.2, jitter: {dist: normal, scale: 0.005, corr: 0.9}}}
  f2l: {delay: {kind: constant, base: 0.2, jitter: {dist: normal, scale: 0.005, corr: 0.9}}}
