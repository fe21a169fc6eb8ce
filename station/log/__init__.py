"""The station log: SQLAlchemy models, engine, migrations, the raw-sample writer, sealing and queries."""

from .db import LogError, UnknownInspectionError, make_engine, resolve_url, session_factory
from .models import Outcome

__all__ = ["LogError", "Outcome", "UnknownInspectionError", "make_engine", "resolve_url", "session_factory"]
