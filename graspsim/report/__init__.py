"""Reports rendered from results files: the documentation's results pages (:mod:`graspsim.report.docs`).

Nothing here computes a run, so this package stays out of the code version that keys stored
results (:func:`graspsim.experiments.sweep.code_version`) and out of the numba cache's digest.
"""
