# A live sweep: a blackout of three lengths × three loss rates (12 s per run).
# `teleop study --scenario study-sweep --out DIR`:
# a blackout of three lengths × three loss rates (both ways), 9 conditions per stabilizer.
duration: 12.0
config:
  follower: {environment: {damping: 30.0}}
netem:
  l2f: {delay: {kind: constant, base: 0.1}, loss: {kind: bernoulli, p: 0.0}}
  f2l: {delay: {kind: constant, base: 0.1}, loss: {kind: bernoulli, p: 0.0}}
events:
  - {at: 4.0, blackout: {duration: 0.5, direction: both}}
sweep:
  events.0.blackout.duration: [0.1, 0.5, 2.0]
  netem.l2f.loss.p,netem.f2l.loss.p: [0.0, 0.05, 0.2]
