"""The ``vcrn`` command line: one module per command group over the library."""
