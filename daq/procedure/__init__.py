"""The acquisition procedure: the fill plan and its limits, relaxation, column checks, campaigns.

It sequences a fill through ``daq.interfaces`` (the devices, the operator, the clock, the run
recorder) and knows no port and no database: ``daq.rig`` opens the rig, ``daq.store`` writes the run.
"""
