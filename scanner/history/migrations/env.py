"""Alembic environment: run by :meth:`scanner.history.History.upgrade` on the connection it passes."""
from alembic import context

from scanner.history.models import Base

connection = context.config.attributes["connection"]
context.configure(connection=connection, target_metadata=Base.metadata,
                  render_as_batch=connection.dialect.name == "sqlite")  # SQLite alters tables by copying them
with context.begin_transaction():
    context.run_migrations()
