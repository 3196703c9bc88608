# The paper's Sec. IV benchmark (Table I) with every key at its default.
# Load with `teleop sim --config configs/sim.yaml`; override with --set key=value.
# Units: SI (s, m, N, Ns/m, N/m, J). A test checks that this file equals the defaults.
dof: 1                  # degrees of freedom, 1..6
duration: 50.0          # simulated time, s
seed: 0                 # seeds every channel draw (per direction)

stabilizer:
  name: tbps2           # none | tdpa | tdpa-cf | tdpa-ps | tdpa-eng | tdpa-rad | tbps2
  options: {}           # per stabilizer, e.g. {drift_tau: 0.01, drift_v_max: 2.0}; see docs/algorithms.md

leader:
  period: 0.001         # ΔT_L, s
  xi: 25.0              # lower bound of the hand's excess of passivity ξ, Ns/m
  operator:             # 0.5·a0 + 50·v0 + 10·x0 = f* − f0
    mass: 0.5
    damping: 50.0
    stiffness: 10.0
  force:                # exogenous force f*(t)
    kind: sines         # sines | square | impulse | axes | trace | zero
    amplitude: 100.0    # N; sines: A·(sin(0.5t) + cos(5t))
    hold_min: 1.0       # square: each level held U[hold_min, hold_max] s
    hold_max: 4.0
    seed: 0             # square: switching times
    start: 1.0          # impulse: start, s
    width: 0.1          # impulse: duration, s
    segment: 10.0       # axes: seconds per axis
    frequency: 0.5      # axes: sine frequency, Hz
    order: [0, 1, 2, 3, 4]   # axes: X, Y, Z, rot X, rot Y
    path: null          # trace: file with columns t, f_0..f_{dof-1}

follower:
  period: 0.001         # ΔT_F, s
  environment:          # f3 = K_e·x3 + B_e·v3 + M_e·a3 (spring_damper)
    kind: spring_damper # spring_damper | wall | free | operator
    stiffness: 80.0     # K_e, N/m
    damping: 12.0       # B_e, Ns/m (< 0: assistive)
    mass: 0.0           # M_e, kg
    position: 0.5       # wall position, m
    yield_tau: 2.0      # operator: anchor time constant, s

channel:                # one block per direction
  l2f:
    delay: {kind: paper, base: 0.0, amplitude: 0.0, frequency: 0.15915494309189535, phase: 0.0, path: null,
            jitter: {dist: none, scale: 0.0, corr: 0.0, path: null}}   # paper: D + 0.1·D·cos(t); dist: none | uniform | normal | pareto | paretonormal | table
    loss: {kind: none, p: 0.0, r: 1.0, loss_bad: 1.0, loss_good: 0.0}
    duplicate: 0.0
    order: timestamp    # timestamp | fifo
    outages: []         # [[start_s, duration_s], ...]
  f2l:
    delay: {kind: paper, base: 0.0, amplitude: 0.0, frequency: 0.15915494309189535, phase: 0.0, path: null,
            jitter: {dist: none, scale: 0.0, corr: 0.0, path: null}}
    loss: {kind: none, p: 0.0, r: 1.0, loss_bad: 1.0, loss_good: 0.0}
    duplicate: 0.0
    order: timestamp
    outages: []

live:                   # live processes only (teleop leader / follower)
  session: default      # keys under teleop/<session>/
  link: direct          # direct | proxy (through teleop netem)
  timeout: 0.1          # s without fresh packets → safe state
  ramp: 0.05            # leader force ramp to zero, s
  telemetry_rate: 100.0 # Hz
  telemetry_batch: 5    # samples per telemetry message
  flush_interval: 0.5   # recording flush, s (bounds what SIGKILL loses)
  max_catchup: 20       # ticks run back to back after a stall
  rx_delay: 0.0         # fixed in-process receive delay, s (testing without the proxy)
