"""The mission runner against the mock's world in simulated time, in one process."""
