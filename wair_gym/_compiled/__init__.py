"""Compiled-code plumbing (private): numba's kernel decorator and cache, view tables of
arrays handed to kernels by address, and MuJoCo's C step called from compiled code."""
