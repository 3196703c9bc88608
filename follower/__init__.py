"""The follower process: velocity-controlled robot + environment and the
follower half of the chosen stabilizer (velocity PC, drift compensation), on its own
clock ``ΔT_F``, over Zenoh.

It owns the robot and environment (:mod:`teleop.models`) and the follower half's
state (:class:`teleop.stabilizers.FollowerState`); it sees the leader only through
:class:`teleop.stabilizers.L2F` messages. Until the live process lands, the same
halves run offline in :mod:`teleop.sim`.
"""
