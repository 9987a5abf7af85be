"""Session manager, runner threads, pacing, sample writer (issue 5)."""
