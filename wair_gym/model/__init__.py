"""The MuJoCo Husky Carbon: MJCF built with MjSpec from the parameter set, thrusters, ramp scene."""
