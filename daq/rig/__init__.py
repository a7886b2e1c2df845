"""The rig: its profiles (``profile``, the ``rigs.toml`` file) and the opening of its ports (``bench``).

This is the one place in ``daq`` outside the drivers that opens a port: ``bench.open_bench``
opens and connects the balance, stepper and tapper behind a profile's URLs and hands the
procedure a ``daq.procedure.devices.Devices``, typed with ``daq.interfaces``; the procedure
never knows which driver or which kind of port is behind it.
"""
