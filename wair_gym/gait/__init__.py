"""The leg gait: the trot's contact schedule and footholds, the trot and stance-force
controllers that track it in MuJoCo, and their compiled kernels."""
