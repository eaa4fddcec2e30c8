"""Hermite-Simpson direct collocation for the smallest friction-cone-admissible thrust wrench."""
