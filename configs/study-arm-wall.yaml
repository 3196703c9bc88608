# A live contact study: the MuJoCo arm pressing on a 5 kN/m wall, 200 ms ± 5 ms each way (30 s per run).
# `teleop study --scenario study-arm-wall --stabilizers none,tdpa,tbps2 --out DIR`:
# five presses of 3 s on the wall, reached 3 cm ahead, through the netem proxy with jitter.
duration: 30.0
config:
  stabilizer: {options: {v_max: 1.0}}
  leader:
    period: 0.001
    xi: 5.0
    operator: {mass: 0.3, damping: 15.0, stiffness: 80.0}
    force: {kind: presses, amplitude: 4.0, start: 0.5, width: 3.0, segment: 6.0}
  follower:
    period: 0.001
    device: {kind: mujoco}
    arm: {wall: {position: 0.03, stiffness: 5000.0, damping: 20.0}}
netem:
  l2f: {delay: {kind: constant, base: 0.2, jitter: {dist: normal, scale: 0.005, corr: 0.9}}}
  f2l: {delay: {kind: constant, base: 0.2, jitter: {dist: normal, scale: 0.005, corr: 0.9}}}
