"""The leader process: operator hand + haptic device simulation and the
leader half of the chosen stabilizer, on its own clock ``ΔT_L``, over Zenoh.

It owns the operator model (:mod:`teleop.models`) and the leader half's state
(:class:`teleop.stabilizers.LeaderState`); it never reads follower state except
through :class:`teleop.stabilizers.F2L` messages. Until the live process lands, the
same halves run offline in :mod:`teleop.sim`.
"""
