"""Tools that check the repository: the claims check, the tier re-checks of verify.sh, the
re-checks as another CPU computes them, and rescoring. They import the pipeline and the
analyses; nothing imports them but the tests. Each runs from the repo root, as a module
(python -m tools.claims) or as a file (python tools/check_claims.py)."""
