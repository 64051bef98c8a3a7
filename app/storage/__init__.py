"""Persistence: the typed ORM models, engines and sessions, blobs, and the Alembic migrations."""
