"""Layer 3, the tools that run and watch the processes: ``teleop demo``
(:mod:`~tbps_teleop.tools.demo`) and ``teleop status``
(:mod:`~tbps_teleop.tools.status`).
"""
