"""tbps-teleop: networked two-process teleoperation with the TBPS² passivity
stabilizer and six TDPA baselines.

The sub-packages are the layers; each imports only from the layers before it:

0. :mod:`tbps_teleop.core`: stabilizers, device and channel models, configuration,
   the two sides' batched ticks, metrics and the offline simulator (no I/O, no clock);
1. :mod:`tbps_teleop.runtime`: wire format, authentication, the Zenoh link, the live
   loop around a node, recordings, real-time scheduling, the process launcher;
2. the processes, one package each: :mod:`tbps_teleop.leader`,
   :mod:`tbps_teleop.follower`, :mod:`tbps_teleop.netem`, :mod:`tbps_teleop.dashboard`
   (none imports another);
3. :mod:`tbps_teleop.studies` (the paper's offline studies and the live ones) and
   :mod:`tbps_teleop.tools` (``teleop demo``, ``teleop status``);
4. the command line: :mod:`tbps_teleop.cli` and one module per subcommand in
   :mod:`tbps_teleop.commands`.

:mod:`tbps_teleop.configs` holds the shipped scenarios (package data).
"""

__version__ = "0.1.0"
