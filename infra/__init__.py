"""Machinery below every step, analysis and tool, with no science of its own: files written
whole (files), the step stamps and times of reproduce.sh (stamps), the generated doc blocks
(doc_blocks), run_main and process pools (processes), a split's rows made by workers or Ray
actors (shards), the quick start's sample and its tracked records (quick_sample), the machine
a measurement was made on (machine), an earlier commit's module (git_versions), the
comparison tolerances (tolerances) and the check of a re-rendered sample (sample_check).
Its modules import the standard library, numpy, common.py, regimes.py and each other only;
common.py and regimes.py import nothing from here (tests/test_layout.py holds both)."""
