"""The shipped scenarios, installed with the package (:func:`tbps_teleop.core.config.shipped`).

``sim.yaml`` (every key at its default), ``live.yaml`` (the live processes' defaults,
which ``--config FILE`` is layered on), ``demo.yaml`` (what ``teleop demo`` runs: a
desktop device's scale), the paper's showcases (``case.yaml``,
``assistive-impulse.yaml``), ``experiment.yaml`` (Sec. V), ``multirate-lossy.yaml``,
``study-faults.yaml``, the MuJoCo arm's (``arm-wall.yaml``, ``study-arm-wall.yaml``,
``arm-6dof.yaml``) and the TLS templates under ``zenoh/``.
"""
