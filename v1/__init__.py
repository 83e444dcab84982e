"""v1, the classical baseline's code, and v2's (their steps and predict.py loaders:
baseline_cv.py, baseline_v2.py):
  detect   the mask, the blob, its readings and pose; the timing loop, the run writing,
           the blob score, the batch wrappers and the scored loader every classical
           method shares
  radial   v2's radial scale on v1's answers (k fitted on train)
"""
