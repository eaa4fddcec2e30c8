"""What every layer shares: the robot's parameters, the rule of each user-facing quantity,
the ramp's geometry, statics on a slope, rotations, input validation and config hashing."""
