"""Simulated rig (balance, stepper, tapper) speaking the real wire protocols."""
