"""Configuration, database engine, security, audit, logging."""
