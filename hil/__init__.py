"""Hardware in the loop: serial link, emulator, the 200 Hz command (``stewart.hil``, ``hil/``).

Modules: :mod:`stewart.hil.protocol.slip` and :mod:`stewart.hil.protocol` (the bytes,
``hil/PROTOCOL.md``), :mod:`stewart.hil.transport` (ports and the blocking, timed read),
:mod:`stewart.hil.servo_map` (physical crank angles <-> firmware angles),
:mod:`stewart.hil.failsafe` (command guard, watchdog), :mod:`stewart.hil.plant` (the link as a
:class:`stewart.control.interfaces.Plant`), :mod:`stewart.hil.logwriter` (the crash-surviving log),
:mod:`stewart.hil.runner` (``stewart hil``), :mod:`stewart.hil.emulator` (``stewart
emulate``: the device, its physics, settings, safety monitor and pseudo-terminal),
:mod:`stewart.hil.bench` (``stewart bench hil``), :mod:`stewart.hil.replay` (``stewart
replay``), :mod:`stewart.hil.commands` (the CLI), :mod:`stewart.hil.servo_setup` (``stewart
servo``: the servos' signs and zeros).
"""
