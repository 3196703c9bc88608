# Paper Sec. IV-B assistive check: B_e = -100 Ns/m, D = 100 ms, impulse force.
duration: 50.0
leader:
  force: {kind: impulse, amplitude: 100.0, start: 1.0, width: 0.1}
follower:
  environment: {damping: -100.0}
channel:
  l2f: {delay: {kind: paper, base: 0.1}}
  f2l: {delay: {kind: paper, base: 0.1}}
