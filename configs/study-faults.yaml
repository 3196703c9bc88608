# A live fault study: 100 ms each way, a blackout, loss, a delay step (20 s per run).
# `teleop study --scenario study-faults --out DIR`:
# 100 ms each way, then a 0.5 s blackout, 20 % loss, a delay step to 300 ms and back.
duration: 20.0
config:
  follower: {environment: {damping: 30.0}}
netem:
  l2f: {delay: {kind: constant, base: 0.1}}
  f2l: {delay: {kind: constant, base: 0.1}}
events:
  - {at: 4.0, blackout: {duration: 0.5, direction: both}}
  - {at: 8.0, set: {l2f: {loss: {kind: bernoulli, p: 0.2}}, f2l: {loss: {kind: bernoulli, p: 0.2}}}}
  - {at: 12.0, set: {l2f: {loss: {kind: none}, delay: {base: 0.3}}, f2l: {loss: {kind: none}, delay: {base: 0.3}}}}
  - {at: 16.0, set: {l2f: {delay: {base: 0.1}}, f2l: {delay: {base: 0.1}}}}
