"""Rerun logging: entity paths, blueprint, arm geometry (issue 5)."""
