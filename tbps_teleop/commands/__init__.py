"""The ``teleop`` subcommands, one module each (``add(sub)`` registers its parser)."""
