"""The server's database: SQLAlchemy 2 models, engines, and migrations to head."""
