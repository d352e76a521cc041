"""The calibration engine: mechanism-agnostic; imports no plugin."""
