"""Controllers that drive a WairHusky environment: observation or state in, env action out."""
