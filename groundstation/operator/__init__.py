"""Operator input: gamepad (pygame) and the command vocabulary shared with keyboard and scripts."""
