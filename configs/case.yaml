# Paper Sec. IV-A case simulation: D = 200 ms, B_e = 12 Ns/m, aperiodic square wave.
duration: 50.0
leader:
  force: {kind: square, amplitude: 50.0}
follower:
  environment: {damping: 12.0}
channel:
  l2f: {delay: {kind: paper, base: 0.2}}
  f2l: {delay: {kind: paper, base: 0.2}}
