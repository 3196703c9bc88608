# What `teleop demo` runs when no --config is given: the point robot at a haptic device's scale.
# A sigma.7-class leader (20 N peak, ±65 mm, 2 m/s), a hand of 0.3 kg, 20 Ns/m, 100 N/m pushed
# by a 4 N script that moves the handle ±4 cm at up to 0.2 m/s, a soft spring–damper at the
# follower, and the Sec. V network: 100 + 20 sin(t) ms each way through the proxy. Layered on
# live.yaml like any --config; `teleop sim --config demo` runs it offline.
stabilizer: {name: tbps2, options: {f_max: 20.0, v_max: 2.0}}  # options every stabilizer has (--compare)
leader:
  xi: 15.0              # the hand margin, Ns/m: below the hand's 20 Ns/m damping
  operator: {mass: 0.3, damping: 20.0, stiffness: 100.0}
  force: {kind: sines, amplitude: 4.0}
  device: {preset: sigma7}
follower:
  environment: {kind: spring_damper, stiffness: 80.0, damping: 12.0}
channel:
  l2f: {delay: {kind: sine, base: 0.1, amplitude: 0.02}}
  f2l: {delay: {kind: sine, base: 0.1, amplitude: 0.02}}
