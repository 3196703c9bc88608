# A harder network than the paper's: 1 kHz / 800 Hz, jittered delay, bursts, duplicates.
# 100 ms ± 20 ms sinusoidal delay with correlated jitter, Gilbert–Elliott bursts, duplicates, reordering.
duration: 20.0
leader: {period: 0.001}
follower: {period: 0.00125}
channel:
  l2f:
    delay: {kind: sine, base: 0.1, amplitude: 0.02, jitter: {dist: normal, scale: 0.005, corr: 0.9}}
    loss: {kind: gilbert_elliott, p: 0.01, r: 0.2, loss_bad: 0.8, loss_good: 0.001}
    duplicate: 0.02
  f2l:
    delay: {kind: sine, base: 0.1, amplitude: 0.02, phase: 1.0, jitter: {dist: uniform, scale: 0.004}}
    loss: {kind: bernoulli, p: 0.05}
    duplicate: 0.02
