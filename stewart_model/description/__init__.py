"""Descriptions of the platform for other tools: the URDF (with its loop closures) and MJCF.

Both are generated from the parameter file; :mod:`stewart.description.urdf` writes the
committed ``urdf/stewart_platform.urdf``, :mod:`stewart.description.mjcf` the MuJoCo export.
"""
