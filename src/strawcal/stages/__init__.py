"""Calibration stages: design -> evaluate -> analyse -> write outputs."""
