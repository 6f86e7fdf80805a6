"""The vehicles' closed-loop response to the ground station's setpoints, measured and fitted."""
