"""Deprecated name of :mod:`placebench.checks` (renamed in issue 23: these functions check arguments, they do
not parse them); importing it warns and gives :mod:`placebench.checks` itself."""

from placebench.deprecation import alias_module

alias_module(__name__, "placebench.checks")
