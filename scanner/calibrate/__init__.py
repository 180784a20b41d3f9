"""Head calibration from a regrind-calib/1 capture (docs/calibration.md)."""
