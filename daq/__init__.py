"""Acquisition: serial drivers, the acquisition procedure, the run store and the ``daq`` CLI."""
