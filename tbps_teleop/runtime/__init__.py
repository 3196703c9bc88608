"""Layer 1, the runtime: what turns a core node into a live process.

* :mod:`~tbps_teleop.runtime.wire`: packet encoding; :mod:`~tbps_teleop.runtime.auth`:
  session keys and packet tags; :mod:`~tbps_teleop.runtime.link`: Zenoh keys and
  sessions; :mod:`~tbps_teleop.runtime.timesync`: clock offsets between machines;
* :mod:`~tbps_teleop.runtime.process`: the live loop around an endpoint;
  :mod:`~tbps_teleop.runtime.tick`: a side's whole tick in one compiled call;
  :mod:`~tbps_teleop.runtime.realtime`: scheduling and the rate keeper;
  :mod:`~tbps_teleop.runtime.signals`: clean shutdown;
* :mod:`~tbps_teleop.runtime.recording`: per-tick recordings;
* :mod:`~tbps_teleop.runtime.device_link`: external hardware devices;
* :mod:`~tbps_teleop.runtime.args`, :mod:`~tbps_teleop.runtime.launch`: shared
  command-line parsing and the process launcher.
"""
