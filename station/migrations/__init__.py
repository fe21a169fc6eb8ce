"""Alembic migration scripts of the station log (configured from code by station.log.migrate)."""
