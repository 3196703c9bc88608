"""The netem proxy: a Zenoh proxy between leader and follower applying the
impairment models of :mod:`tbps_teleop.core.channel` (delay, jitter, loss, duplication,
ordering, outages) per direction, seeded and reconfigurable live. It owns only
queues and impairment state and forwards payloads as opaque bytes.
"""
