"""tbps-teleop shared core: stabilizers, device models, channel models, config and
the offline simulator, imported by the leader, follower, netem and dashboard.

Layout:

* :mod:`teleop.stabilizers`: one module per stabilizer, each a pure leader half and
  follower half (no I/O, no clock, batched numpy arrays).
* :mod:`teleop.models`: operator hand, force profiles, follower robot, environments.
* :mod:`teleop.channel`: delay, jitter, loss, duplication, ordering, outages.
* :mod:`teleop.config`: typed configuration, YAML, ``--set`` overrides, clear errors.
* :mod:`teleop.sim`: the batched multi-rate offline simulator.
* :mod:`teleop.metrics`: drift, Spearman, margins.
* :mod:`teleop.cli`: the ``teleop`` command.
"""

__version__ = "0.1.0"
