"""Platform parameters: the one source of truth for the geometry, masses and limits.

A parameter file is TOML (see ``stewart_model/platforms/default.toml``). Lengths are in
metres, masses in kilograms, inertias in kg m^2, speeds in rad/s. Angles are written in
degrees in the file, under keys that end in ``_deg`` (the file is an edge where people
type numbers from drawings and from the thesis's Table II); inside the code they are
radians. :func:`load_params` reads and validates a file into :class:`PlatformParams`;
every invalid field raises :class:`~stewart.exceptions.ParameterError` naming the
field, the value and the allowed range.

The package's modules: :mod:`.parts` (a link's mass properties, the servo's limits and
model), :mod:`.platform` (:class:`PlatformParams` and its checks), :mod:`.schema` (the
file's keys, types and shapes), :mod:`.loader` (file -> parameters) and :mod:`.writer`
(parameters -> table and TOML). Every name is exported here, lazily.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "LinkParams": "parts",
    "ServoDynamicsParams": "parts",
    "ServoParams": "parts",
    "IDENTITY_FILM_MAP": "platform",
    "MIRROR_SIGNS": "platform",
    "N_LEGS": "platform",
    "PER_LEG_OVERRIDES": "platform",
    "PlatformParams": "platform",
    "field_names": "platform",
    "home_leg_heights": "platform",
    "FILE_SCHEMA": "schema",
    "OPTIONAL_SECTIONS": "schema",
    "check_file_table": "schema",
    "CALIBRATION_KEYS": "loader",
    "DEFAULT_PARAMS_PATH": "loader",
    "load_params": "loader",
    "params_from_dict": "loader",
    "dump_params": "writer",
    "params_to_dict": "writer",
})
