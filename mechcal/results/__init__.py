"""Results assembled as xarray datasets beyond a single calibration (layer 6: may import everything below)."""
