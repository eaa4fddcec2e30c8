"""Leg kinematics and the scripted trot controller that tracks the gait in MuJoCo."""
