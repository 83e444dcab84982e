"""Tools that check the repository: each runs as a module from the repo root (python -m tools.claims)."""
