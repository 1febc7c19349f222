"""Why a student's blocks are wrong, not only that they are.

`hypotheses` turns each known mistake into the blocks it would produce, `diagnose` ranks them
against the student's, `equivalence` lists what is accepted although it differs from GTSAM's
numbers (each rule exact), and `removed_api` names library calls today's numpy and scipy removed.
"""
