"""Calibration of real captures: camera-MoCap extrinsic, clock offset, reference poses (to come)."""
