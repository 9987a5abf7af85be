"""Reproductions of the seed papers experiments (issue 4)."""
