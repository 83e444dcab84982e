"""The analyses: every script here reads data/ and runs/ and writes one out/<name>.json (and,
with --readme, the block of the docs made from it). Run each from the repo root as
`python analyses/<name>.py`; tools/check_claims.py re-makes them in verify.sh's tier 2."""
