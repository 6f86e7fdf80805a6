"""Closed-loop payload simulation with wind gusts (paper §IV) and `groundstation sim`."""
