"""A flight assembled once, from the `fly` flags to the cleanup: the target's vehicles, the
runner's config, the log and the live view (see README.md)."""
