"""Acquisition: serial drivers, the rig (profiles, its ports), the procedure, the run store and the ``daq`` CLI."""
