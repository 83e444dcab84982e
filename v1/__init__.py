"""v1, the classical baseline's code (its step and predict.py loaders: baseline_cv.py):
  detect   the mask, the blob, its readings and pose; the timing loop, the run writing,
           the blob score and the batch wrappers every classical method shares
"""
