"""Features off, results unchanged: today's Table II visits (macro paper + accurate schemes, micro
with a fixed seed) against the golden file tests/data/golden_table2.npz, written by
tests/data/make_golden_table2.py before robot failures (issue 12) were added."""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "data"))
from make_golden_table2 import compute  # noqa: E402

GOLDEN = os.path.join(os.path.dirname(__file__), "data", "golden_table2.npz")


def test_table2_visits_bit_identical_to_golden():
    gold = np.load(GOLDEN)
    now = compute()
    assert sorted(gold.files) == sorted(now)
    for k in gold.files:
        np.testing.assert_array_equal(now[k], gold[k], err_msg=k)
