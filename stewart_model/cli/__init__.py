"""The ``stewart`` command line: :func:`main` and the physics package's own subcommands.

Every package registers its subcommands through the ``stewart.commands`` entry points, so
that this package never imports a package above it.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "build_parser": "app",
    "main": "app",
})
