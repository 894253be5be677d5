"""The synthetic studio: exact silhouettes (more to come: motions, noise)."""
