"""Layer 0, the core: what the simulator and the live processes share, with no I/O
and no clock.

* :mod:`~tbps_teleop.core.stabilizers`: one module per stabilizer (pure halves);
* :mod:`~tbps_teleop.core.compiler`: the compiled-kernel decorator and its cache;
* :mod:`~tbps_teleop.core.messages`: the two wire payloads, ``L2F`` and ``F2L``;
* :mod:`~tbps_teleop.core.models`: operator hand, force profiles, robot, environments;
* :mod:`~tbps_teleop.core.devices`: device presets and limits;
* :mod:`~tbps_teleop.core.channel`: delay, jitter, loss, duplication, ordering, outages;
* :mod:`~tbps_teleop.core.config`: typed configuration, YAML, ``--set`` overrides;
* :mod:`~tbps_teleop.core.node`: each side's tick batched over trials;
* :mod:`~tbps_teleop.core.metrics`: drift, tracking error, Spearman, margins;
* :mod:`~tbps_teleop.core.sim`: the batched multi-rate offline simulator and replay.
"""
