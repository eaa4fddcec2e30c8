"""Gymnasium environments of thruster-assisted incline walking."""
