"""Hardware in the loop: serial link, emulator, the 200 Hz command (issue 5).

Modules: :mod:`hil.slip` and :mod:`hil.protocol` (the bytes, ``hil/PROTOCOL.md``),
:mod:`hil.transport` (ports and the blocking, timed read), :mod:`hil.servo_map` (physical
crank angles <-> firmware angles), :mod:`hil.failsafe` (command guard, watchdog),
:mod:`hil.plant` (the link as a :class:`control.interfaces.Plant`), :mod:`hil.logwriter`
(the crash-surviving log), :mod:`hil.runner` (``stewart hil``), :mod:`hil.emulator` and
:mod:`hil.emulator_physics` (``stewart emulate``), :mod:`hil.bench` (``stewart bench
hil``), :mod:`hil.replay` (``stewart replay``), :mod:`hil.commands` (the CLI).
"""
