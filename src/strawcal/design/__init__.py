"""Coded experimental designs (pure: arrays in, arrays out)."""
