"""Deprecated name of :mod:`placebench.sharded_extraction` (moved in issue 23: sharded descriptor extraction is
not a sweep, though sweeps use it); importing it warns and gives the new module itself."""

from placebench.deprecation import alias_module

alias_module(__name__, "placebench.sharded_extraction")
