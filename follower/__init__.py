"""The follower process: velocity-controlled robot + environment and the
follower half of the chosen stabilizer (velocity PC, drift compensation), on its own
clock ``ΔT_F``, over Zenoh.

It owns the robot and environment (:mod:`tbps_teleop.core.models`) and the follower half's
state (:class:`tbps_teleop.core.stabilizers.FollowerState`); it sees the leader only through
:class:`tbps_teleop.core.stabilizers.L2F` messages. Until the live process lands, the same
halves run offline in :mod:`tbps_teleop.core.sim`.
"""
