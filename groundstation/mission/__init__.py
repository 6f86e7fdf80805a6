"""The mission: a pure state machine, safety monitors and the async runner (see README.md)."""
