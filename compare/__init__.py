"""compare: proves that `native` and `slam_gtsam` agree, or says where they do not.

Imports both pipelines; nothing imports `compare`.
"""
