"""Measured buses against the model: one mission (validate, calibrate, road load from the traction force) and
a measured fleet (fleet)."""
