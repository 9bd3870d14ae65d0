"""Run logs: the sampler's MCAP and rerun sinks and the training loss log."""
