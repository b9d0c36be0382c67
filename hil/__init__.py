"""Hardware in the loop: serial link, emulator, the 200 Hz command (issue 5)."""
