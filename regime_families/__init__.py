"""Regime families too large to live in regimes.py: each module holds one family's effect
record, draws and side-file columns, and imports only numpy and responses.py."""
