"""SQLAlchemy 2 ORM models (issue 5)."""
