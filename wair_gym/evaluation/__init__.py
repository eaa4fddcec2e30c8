"""Seeded evaluation of controllers and policies through the WairHusky environments."""
