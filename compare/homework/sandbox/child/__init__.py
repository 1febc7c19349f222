"""The child side of the homework sandbox: every module here is bound into the sandbox.

`worker` is run as a file (``python -I worker.py``) and loads the other modules of this folder
beside itself by path; none of them imports `compare`, `native` or `slam_gtsam`.
"""
