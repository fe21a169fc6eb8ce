"""Alembic migration scripts of the office schema (configured from code by station.office.migrate)."""
