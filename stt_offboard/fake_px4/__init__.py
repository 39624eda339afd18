"""A fake PX4 autopilot that behaves, as far as a companion computer can tell, like PX4."""
