"""The compiled parts: the C fast paths, each next to the code it accelerates.

``stewart._fastpath`` (stewart_model/_fastpath.c: the IK and the full model's integrator
stage) and ``stewart.control._fastpath`` (control/_fastpath.c: the Kalman, outlier-gate,
MHE and MPC kernels) share the buffer helpers of stewart_model/_fastpath.h. Everything else
is in pyproject.toml. Both extensions are optional: where they do not build (no C
compiler), the install goes on and stewart_model/fastpath.py and control/fastpath.py hand
the callers None, so that they use the numpy code instead.
"""

from setuptools import Extension, setup

HEADER = "stewart_model/_fastpath.h"

setup(ext_modules=[
    Extension("stewart._fastpath", ["stewart_model/_fastpath.c"], depends=[HEADER],
              include_dirs=["stewart_model"], optional=True, extra_compile_args=["-O3"]),
    Extension("stewart.control._fastpath", ["control/_fastpath.c"], depends=[HEADER],
              include_dirs=["stewart_model"], optional=True, extra_compile_args=["-O3"]),
])
