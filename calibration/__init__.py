"""Calibration of real captures against motion capture: camera-to-marker extrinsic, clock offset,
reference poses, synthetic captures, and the import into dataset format 1 (docs/CALIBRATION.md)."""
