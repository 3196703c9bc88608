"""The leader process: operator hand + haptic device simulation and the
leader half of the chosen stabilizer, on its own clock ``ΔT_L``, over Zenoh.

It owns the operator model (:mod:`tbps_teleop.core.models`) and the leader half's state
(:class:`tbps_teleop.core.stabilizers.LeaderState`); it never reads follower state except
through :class:`tbps_teleop.core.stabilizers.F2L` messages. Until the live process lands, the
same halves run offline in :mod:`tbps_teleop.core.sim`.
"""
