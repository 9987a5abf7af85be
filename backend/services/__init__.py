"""DB-facing logic used by routes and the runtime (issue 5)."""
