"""The fleet's office: the PostgreSQL database that receives every station's sealed records once (docs/fleet.md).

``models`` (the schema, created only by the Alembic migrations in ``migrations/``), ``db`` (engine, errors),
``migrate`` (upgrade from code), ``ingest`` (one batch of record bundles, one transaction), ``verify`` (every
station's chain and signatures), ``quality`` (cross-station quality).
"""
