"""``python -m emdb_kg`` runs the ``emdb-kg`` command line."""

from __future__ import annotations

from emdb_kg.cli import console_main

console_main()
