# The live processes' defaults (leader 1 kHz, follower 800 Hz), under every --config.
# teleop leader / follower / demo / study load this file (installed with the package) and
# layer --config FILE and --set on it. drift_ref applies to the drift-compensating
# stabilizers only.
dof: 1
# device limits (N, m/s); the follower is pulled to the received leader position
stabilizer: {name: tbps2, options: {f_max: 500.0, v_max: 10.0, drift_ref: position}}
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
  realtime: auto      # SCHED_FIFO for the control loop where the OS allows it
  rt_priority: 50
