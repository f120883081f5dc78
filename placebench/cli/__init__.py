"""The ``placebench`` command line."""
