"""Tests of the Bluesky extra (daq/bluesky); skipped without it."""
