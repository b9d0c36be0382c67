"""The one compiled part: stewart_model/_fastpath.c (the tick's numeric fast paths).

Everything else is in pyproject.toml. The extension is optional: where it does not build
(no C compiler), the install goes on and stewart_model/fastpath.py uses the numpy code instead.
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("stewart._fastpath", ["stewart_model/_fastpath.c"],
                             optional=True, extra_compile_args=["-O3"])])
