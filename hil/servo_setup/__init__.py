"""``stewart servo``: find each servo's sign and zero over the serial link, write the map.

Modules: :mod:`~stewart.hil.servo_setup.steps` (the step logic, the keys, the map file),
:mod:`~stewart.hil.servo_setup.runner` (the link with ``stewart hil``'s start-up, fail-safe
and exit), :mod:`~stewart.hil.servo_setup.script` (the scripted form),
:mod:`~stewart.hil.servo_setup.terminal` (the interactive form),
:mod:`~stewart.hil.servo_setup.search` (the procedure by eye, as code),
:mod:`~stewart.hil.servo_setup.commands` (the CLI). The manual: docs/servo_setup.md.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "Action": "steps",
    "ServoSetup": "steps",
    "write_servo_map": "steps",
    "SetupRun": "runner",
    "SetupSettings": "runner",
    "run_servo_setup": "runner",
    "run_actions": "runner",
    "parse_script": "script",
    "level_by_eye": "search",
})
