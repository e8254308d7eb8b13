"""pincal's version, in a module of its own: the command line imports it without the package's
``__init__``, which Python skips when a folder named ``pincal`` in the current folder (the
clone's parent) shadows it."""

__version__ = "0.2.0"
