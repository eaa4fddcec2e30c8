"""Model files shipped with wair_gym: the base MJCF that the Husky Carbon scene builder extends."""
