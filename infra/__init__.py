"""Machinery below every step, analysis and tool, with no science of its own: the comparison
tolerances and the check of a re-rendered sample. It imports common.py and regimes.py only;
common.py imports nothing from here."""
