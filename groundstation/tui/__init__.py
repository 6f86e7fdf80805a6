"""The operator's terminal UI: a view of the runner's records and a source of commands."""
