"""Expert demonstrations: rolled out by the collocation and MPC controllers, saved as datasets."""
