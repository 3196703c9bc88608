# Default scenario of the live processes (teleop leader / follower / demo): both load
# this file so they agree on stabilizer and DoF. Leader 1 kHz, follower 800 Hz.
dof: 1
stabilizer: {name: tbps2, options: {f_max: 500.0, v_max: 10.0}}   # device limits, N and m/s
leader:
  period: 0.001
  xi: 25.0
  force: {kind: sines, amplitude: 100.0}
follower:
  period: 0.00125
  environment: {kind: spring_damper, stiffness: 80.0, damping: 12.0}
live:
  session: default
  link: direct
  timeout: 0.1
  ramp: 0.05
