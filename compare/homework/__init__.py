"""slam-xcheck homework: check a course-API implementation against GTSAM, function by function.

The student's files run in a child process (`compare.homework.worker`), which imports this
package; the public names below are therefore loaded lazily, so that the child never imports
GTSAM or the checks.
"""
