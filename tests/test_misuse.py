"""A regression from review that belongs in tests/core/test_modules.py (synthesize_controller), kept here
while that file is being changed elsewhere; the other regressions of this file now live in the files that
mirror their modules."""

import numpy as np

from mosaic_drake.core.modules import synthesize_controller


def test_nearly_symmetric_q_does_not_abort_drake():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K, *_ = synthesize_controller(A, B, [[1e6, 1e-5], [0.0, 1.0]], 1.0)
    assert np.all(np.isfinite(K))
